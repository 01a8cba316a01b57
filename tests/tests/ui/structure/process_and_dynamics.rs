estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * v;
        }
        dynamics(rk4) {
            x = v;
        }
    }
}

fn main() {}
