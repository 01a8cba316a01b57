estimator_core::model! {
    model M {
        states { x, y }
        inputs { v }
        process(dt) { x = x + dt * v.powf(e); y = y; }
    }
}

fn main() {}
