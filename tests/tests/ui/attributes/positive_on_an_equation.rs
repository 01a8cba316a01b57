estimator_core::model! {
    model M {
        states { x }
        params { k = 1.0 }
        process(dt) { #[positive] x = x + dt * k; }
        observation Pos() { p = x; }
        filter F estimates { k }
    }
}

fn main() {}
