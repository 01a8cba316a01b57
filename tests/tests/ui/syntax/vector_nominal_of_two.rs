estimator_core::model! {
    model M {
        states { x }
        params { g[3] = [0.0, 9.81] }
        process(dt) {
            x = x + dt * g_z;
        }
    }
}

fn main() {}
