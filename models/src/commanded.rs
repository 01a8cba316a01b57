//! A unicycle driven by *commanded* speed and turn rate, as in the UTIAS MRCLAM logs: the commanded
//! yaw rate carries a scale error and a bias against the real one, phi' = s * omega - b.

estimator_core::model! {
    /// A unicycle whose real yaw rate is s * omega - b for a commanded rate omega; a camera at the
    /// axle, aligned with the body, measures range and bearing to landmarks.
    pub model CommandedUnicycle {
        states { x, y, #[angle] phi }
        inputs {
            /// Commanded forward speed [m/s].
            v,
            /// Commanded yaw rate [rad/s].
            omega,
        }
        params {
            /// Yaw-rate bias [rad/s].
            b = 0.0,
            /// Yaw-rate scale factor [-].
            s = 1.0,
        }
        process(dt) {
            x = x + dt * v * phi.cos();
            y = y + dt * v * phi.sin();
            phi = phi + dt * (s * omega - b);
        }
        /// Range and bearing to a landmark at (xa, ya).
        observation RangeBearing(xa, ya) {
            #[positive] range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
            #[angle] bearing = (ya - y).atan2(xa - x) - phi;
        }
        /// Pose only: the commands are taken as they are.
        filter PlainEkf estimates {}
        /// Pose and yaw-rate bias.
        filter BiasEkf estimates { b }
        /// Pose, yaw-rate bias and scale factor.
        filter BiasScaleEkf estimates { b, s }
    }
}
