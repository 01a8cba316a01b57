estimator_core::model! {
    model M {
        states { #[rotation] q }
        inputs { #[rotation] w }
        process(dt) {
            q_w = q_w;
            q_x = q_x;
            q_y = q_y;
            q_z = q_z;
        }
    }
}

fn main() {}
