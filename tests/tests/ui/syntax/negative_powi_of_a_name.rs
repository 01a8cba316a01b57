estimator_core::model! {
    model M {
        states { x, y }
        inputs { v }
        params { k = 2.0 }
        process(dt) { x = x + dt * v.powi(-k); y = y; }
    }
}

fn main() {}
