estimator_core::model! {
    model M {
        states { p[2] }
        process(dt) {
            p_x = p_x;
            p_y = p_y;
        }
    }
}

fn main() {}
