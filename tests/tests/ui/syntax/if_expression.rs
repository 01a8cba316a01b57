estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = if v > 0.0 { x + dt * v } else { x };
        }
    }
}

fn main() {}
