estimator_core::model! {
    model M {
        states { #[rotation] q }
        params { m[3] = [0.2, 0.0, -0.4] }
        process(dt) {
            q_w = q_w;
            q_x = q_x;
            q_y = q_y;
            q_z = q_z;
        }
        observation Magnetometer() {
            m_x = 5.0 * q_w;
            mag_y = m_x;
        }
    }
}

fn main() {}
