estimator_core::model! {
    #[jacobians(symbolic)]
    #[jacobians(autodiff)]
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * v;
        }
    }
}

fn main() {}
