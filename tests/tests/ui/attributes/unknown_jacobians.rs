estimator_core::model! {
    #[jacobians(symbolik)]
    model M {
        states { x }
        inputs { v }
        process(dt) {
            x = x + dt * v;
        }
    }
}

fn main() {}
