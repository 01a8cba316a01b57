estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = 2 * x + dt * v;
        }
    }
}

fn main() {}
