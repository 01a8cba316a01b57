estimator_core::model! {
    model M {
        states { x }
        inputs { v }
    }
}

fn main() {}
