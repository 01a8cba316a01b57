estimator_core::model! {
    model M {
        states { x, y }
        inputs { v }
        params { k = 1.0 }
        process(dt) { let mut w = v; x = x + dt * w; y = y; }
    }
}

fn main() {}
