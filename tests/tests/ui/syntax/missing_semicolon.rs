estimator_core::model! {
    model M {
        states { x, y }
        inputs { v }
        params { k = 1.0 }
        process(dt) {
            x = x + dt * v
            y = y;
        }
    }
}

fn main() {}
