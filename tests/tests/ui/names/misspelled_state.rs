estimator_core::model! {
    model M {
        states { x, #[angle] phi }
        inputs { v }
        process(dt) {
            x = x + dt * v * phii.cos();
            phi = phi;
        }
    }
}

fn main() {}
