estimator_core::model! {
    model M {
        states { x }
        inputs { v }
        params { b = 0.0 }
        process(dt) { x = x + dt * (v - b); }
        observation Pos() { p = x; }
        #[angle]
        filter F estimates { b }
    }
}

fn main() {}
