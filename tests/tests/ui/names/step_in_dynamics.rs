estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        dynamics(euler) {
            x = x + dt * v;
        }
    }
}

fn main() {}
