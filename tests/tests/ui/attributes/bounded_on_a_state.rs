estimator_core::model! {
    model M {
        states { #[bounded(0.0, 1.0)] x }
        params { k = 1.0 }
        process(dt) { x = x + dt * k; }
        observation Pos() { p = x; }
        filter F estimates { k }
    }
}

fn main() {}
