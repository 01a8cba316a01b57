estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * v;
        }
        observation Speed() {
            speed = v;
        }
    }
}

fn main() {}
