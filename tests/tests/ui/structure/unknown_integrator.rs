estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        dynamics(rk5) {
            x = v;
        }
    }
}

fn main() {}
