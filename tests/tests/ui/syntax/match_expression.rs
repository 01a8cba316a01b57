estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) { x = x + dt * match v { _ => 1.0 }; }
    }
}

fn main() {}
