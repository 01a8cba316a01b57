estimator_core::model! {
    model M {
        states { x }
        params { #[positive] #[bounded(0.0, 2.0)] k = 1.5 }
        process(dt) { x = x + dt * k; }
        observation Pos() { p = x; }
        filter F estimates { k }
    }
}

fn main() {}
