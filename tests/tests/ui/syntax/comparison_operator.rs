estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * (v < 1.0);
        }
    }
}

fn main() {}
