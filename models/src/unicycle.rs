//! The lecture's canonical case: a unicycle whose gyroscope reads omega + b, observing landmarks
//! by range and bearing with a lidar mounted d ahead of the axle.

estimator_core::model! {
    /// Unicycle platform; the gyro reads omega + b; the lidar sits d ahead of the axle.
    pub model Unicycle {
        states { x, y, #[angle] phi }
        inputs { v, omega }
        params {
            /// Gyroscope bias [rad/s].
            b = 0.0,
            /// Lidar offset ahead of the axle, "Lx" \[m\].
            d = 0.0,
        }
        process(dt) {
            x = x + dt * v * phi.cos();
            y = y + dt * v * phi.sin();
            phi = phi + dt * (omega - b);
        }
        /// Range and bearing to a landmark at (xa, ya).
        observation RangeBearing(xa, ya) {
            let xs = x + d * phi.cos();
            let ys = y + d * phi.sin();
            #[positive] range = ((xa - xs).powi(2) + (ya - ys).powi(2)).sqrt();
            #[angle] bearing = (ya - ys).atan2(xa - xs) - phi;
        }
        /// The simple EKF: the bias is ignored.
        filter PoseEkf estimates {}
        /// Pose and gyro bias.
        filter BiasEkf estimates { b }
        /// Pose, gyro bias and lidar offset.
        filter BiasOffsetEkf estimates { b, d }
    }
}
