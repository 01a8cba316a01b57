estimator_core::model! {
    model M {
        states { x }
        states { y }
        inputs { v }
        process(dt) { x = x + dt * v; y = y; }
    }
}

fn main() {}
