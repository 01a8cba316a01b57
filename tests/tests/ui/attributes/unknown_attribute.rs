estimator_core::model! {
    model M {
        states { x, #[angel] phi }
        inputs { v }
        process(dt) {
            x = x + dt * v;
            phi = phi;
        }
    }
}

fn main() {}
