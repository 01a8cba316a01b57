estimator_core::model! {
    model M {
        #[angle]
        states { x }
        inputs { v }
        process(dt) { x = x + dt * v; }
    }
}

fn main() {}
