estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        params { x = 1.0 }
        process(dt) {
            x = x + dt * v;
        }
    }
}

fn main() {}
