estimator_core::model! {
    model M {
        states { #[rotation] #[angle] q }
        inputs { w[3] }
        process(dt) {
            q_w = q_w;
            q_x = q_x;
            q_y = q_y;
            q_z = q_z;
        }
    }
}

fn main() {}
