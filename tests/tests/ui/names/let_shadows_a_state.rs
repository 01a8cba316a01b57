estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            let x = 2.0 * v;
            x = x + dt * v;
        }
    }
}

fn main() {}
