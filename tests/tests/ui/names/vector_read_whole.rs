estimator_core::model! {
    model M {
        states { #[rotation] q }
        inputs { w[3] }
        params { b[3] = 0.0 }
        dynamics(rk4) {
            let wx = w - b_x;
            q_w = -0.5 * (q_x * wx + q_y * w_y + q_z * w_z);
            q_x = 0.5 * (q_w * wx + q_y * w_z - q_z * w_y);
            q_y = 0.5 * (q_w * w_y - q_x * w_z + q_z * wx);
            q_z = 0.5 * (q_w * w_z + q_x * w_y - q_y * wx);
        }
    }
}

fn main() {}
