estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * v.clamp(0.0, 1.0);
        }
    }
}

fn main() {}
