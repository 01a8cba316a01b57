trait Gravity {
    const G: f64;
}

impl Gravity for f64 {
    const G: f64 = 9.81;
}

estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        process(dt) { x = x + dt * (v - <f64 as Gravity>::G); }
    }
}

fn main() {}
