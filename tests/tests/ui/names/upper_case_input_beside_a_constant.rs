#[allow(non_upper_case_globals, dead_code)]
const V: f64 = 2.0;

estimator_core::model! {
    model M {
        states { x }
        inputs { V }
        process(dt) { x = x + dt * V; }
    }
}

fn main() {}
