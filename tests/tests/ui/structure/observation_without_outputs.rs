estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * v;
        }
        observation Nothing(xa) {
            let r = xa - x;
        }
    }
}

fn main() {}
