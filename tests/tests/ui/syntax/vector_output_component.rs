estimator_core::model! {
    model M {
        states { #[rotation] q }
        params { g = 9.81 }
        process(dt) {
            q_w = q_w;
            q_x = q_x;
            q_y = q_y;
            q_z = q_z;
        }
        observation Gravity() {
            f[0] = g * 2.0 * (q_x * q_z - q_w * q_y);
        }
    }
}

fn main() {}
