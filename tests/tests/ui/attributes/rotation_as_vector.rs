estimator_core::model! {
    model M {
        states { #[rotation] q[3] }
        inputs { w }
        process(dt) {
            q_x = q_x;
            q_y = q_y;
            q_z = q_z;
        }
    }
}

fn main() {}
