estimator_core::model! {
    model M {
        states { #[rotation] q }
        process(dt) {
            q_w = q_w;
            q_x = q_x;
            q_y = q_y;
            q_z = q_z;
        }
        observation Heading(c[3]) {
            yaw = c_x * q_z;
        }
    }
}

fn main() {}
