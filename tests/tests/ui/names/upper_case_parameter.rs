estimator_core::model! {
    model M {
        states { x, y }
        inputs { v }
        params { Kt = 1.0 }
        process(dt) { x = x + dt * Kt * v; y = y; }
    }
}

fn main() {}
