estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        params { #[bounded(-1.0, -2.0)] k = -1.5 }
        process(dt) { x = x + dt * k * v; }
        observation Pos() { p = x; }
        filter F estimates { k }
    }
}

fn main() {}
