estimator_core::model! {
    model M {
        states { x, y }
        inputs { v }
        process(dt) { x = x + dt * (y = v); y = y; }
    }
}

fn main() {}
