estimator_core::model! {
    model M {
        states { x, phi }
        inputs { v }
        process(dt) {
            x = x + dt * v * cos(phi);
            phi = phi;
        }
    }
}

fn main() {}
