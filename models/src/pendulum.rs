//! The single pendulum of the UW multi-arm pendulum benchmark (Kaheman et al., 2022), in the
//! authors' parametrisation: theta'' = -(k1 theta' - a1 g m1 sin(theta)) / (m1 a1^2 + I1), with
//! theta = pi hanging down. The viscous friction k1 is the unknown; the rest are the authors' values.

estimator_core::model! {
    /// A physical pendulum with viscous friction k1; an encoder measures the angle.
    pub model Pendulum {
        states {
            /// Arm angle; pi hangs down [rad].
            #[angle] theta,
            /// Angular rate [rad/s].
            omega,
        }
        params {
            /// Viscous friction [N m s / rad].
            k1 = 2.2394e-4,
            /// Distance from the pivot to the centre of mass [m].
            a1 = 0.14775490106282646,
            /// Mass [kg].
            m1 = 0.1475845717930773,
            /// Inertia about the centre of mass [kg m^2].
            i1 = 0.00010911850520768577,
            /// Gravity [m/s^2].
            g = 9.81,
        }
        dynamics(rk4) {
            theta = omega;
            omega = -(k1 * omega - a1 * g * m1 * theta.sin()) / (m1 * a1 * a1 + i1);
        }
        /// The arm's encoder.
        observation Encoder() {
            #[angle] angle = theta;
        }
        /// Angle, rate and friction.
        filter FrictionEkf estimates { k1 }
    }
}
