estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) { x = x + dt * max!(v, 0.0); }
    }
}

fn main() {}
