estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        params { b = 0.0, c = 1.0 }
        process(dt) {
            x = x + dt * (v - b);
        }
        observation Position() { p = x; }
        filter Ekf estimates { b, c }
    }
}

fn main() {}
