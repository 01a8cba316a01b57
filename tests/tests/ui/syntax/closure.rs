estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            let f = |a| a;
            x = x + dt * v;
        }
    }
}

fn main() {}
