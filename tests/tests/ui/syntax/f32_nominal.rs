estimator_core::model! {
    model M {
        states { x, y }
        inputs { v }
        params { g = 9.81f64, k = -1.5f32 }
        process(dt) { x = x + dt * v * g; y = y + k; }
    }
}

fn main() {}
