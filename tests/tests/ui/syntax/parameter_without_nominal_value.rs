estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        params { b }
        process(dt) {
            x = x + dt * v;
        }
    }
}

fn main() {}
