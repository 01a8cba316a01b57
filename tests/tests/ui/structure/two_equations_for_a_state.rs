estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * v;
            x = x;
        }
    }
}

fn main() {}
