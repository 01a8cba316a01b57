estimator_core::model! {
    model M {
        states { #[rotation] q }
        inputs { w[3] }
        params { b[3] = 0.0 }
        dynamics(rk4) {
            q_w = -0.5 * (q_x * (w_x - b_x) + q_y * (w_y - b_y) + q_z * (w_z - b_z));
            q_x = 0.5 * (q_w * (w_x - b_x) + q_y * (w_z - b_z) - q_z * (w_y - b_y));
            q_y = 0.5 * (q_w * (w_y - b_y) - q_x * (w_z - b_z) + q_z * (w_x - b_x));
            q_z = 0.5 * (q_w * (w_z - b_z) + q_x * (w_y - b_y) - q_y * (w_x - b_x));
        }
        filter F estimates { q, b }
    }
}

fn main() {}
