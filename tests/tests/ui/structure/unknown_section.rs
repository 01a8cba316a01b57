estimator_core::model! {
    model M {
        state { x }
        inputs { v }
        process(dt) {
            x = x + dt * v;
        }
    }
}

fn main() {}
