estimator_core::model! {
    model M {
        states { x }
        inputs { #[angle] v }
        process(dt) {
            x = x + dt * v;
        }
    }
}

fn main() {}
