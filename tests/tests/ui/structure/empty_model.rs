estimator_core::model! {
    model M {

    }
}

fn main() {}
