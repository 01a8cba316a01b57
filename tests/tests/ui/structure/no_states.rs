estimator_core::model! {
    model M {
        states { }
        inputs { v }
        process(dt) { }
    }
}

fn main() {}
