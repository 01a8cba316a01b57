estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        params { b = 0.0 }
        process(dt) {
            x = x + dt * v;
        }
        filter Ekf estimates {}
        filter Ekf estimates { b }
    }
}

fn main() {}
