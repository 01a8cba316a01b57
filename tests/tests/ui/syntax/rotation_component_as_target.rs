estimator_core::model! {
    model M {
        states { #[rotation] q }
        inputs { w[3] }
        dynamics(rk4) {
            q.w = -0.5 * (q_x * w_x + q_y * w_y + q_z * w_z);
            q_x = 0.5 * (q_w * w_x + q_y * w_z - q_z * w_y);
            q_y = 0.5 * (q_w * w_y - q_x * w_z + q_z * w_x);
            q_z = 0.5 * (q_w * w_z + q_x * w_y - q_y * w_x);
        }
    }
}

fn main() {}
