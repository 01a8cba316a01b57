//! A DC motor with a fast electrical time constant: L / R = 1 ms against a 10 ms mechanical one,
//! stepped by RK4 at 1 ms. Stiff enough that RK4 sits near its stability limit, and driven at rest
//! (v = 0, everything zero), where a dual-number pass once spent most of its time on subnormals
//! (see `estimator_core::autodiff`). A tachometer measures the speed.

estimator_core::model! {
    /// A permanent-magnet DC motor: J w' = kt i - b w, L i' = v - R i - kt w.
    pub model DcMotor {
        states {
            /// Shaft speed [rad/s].
            w,
            /// Armature current \[A\].
            i,
        }
        inputs {
            /// Armature voltage \[V\].
            v,
        }
        params {
            /// Torque (and back-emf) constant [N m / A].
            kt = 0.05,
            /// Armature resistance \[ohm\].
            r = 1.0,
            /// Armature inductance \[H\].
            l = 1e-3,
            /// Rotor inertia [kg m^2].
            j = 2.5e-4,
            /// Viscous friction [N m s / rad].
            b = 1e-5,
        }
        dynamics(rk4) {
            w = (kt * i - b * w) / j;
            i = (v - r * i - kt * w) / l;
        }
        /// A tachometer on the shaft.
        observation Tachometer() {
            speed = w;
        }
        /// Speed and current, every parameter taken as known.
        filter SpeedEkf estimates {}
        /// Speed, current and the torque constant.
        filter TorqueConstantEkf estimates { kt }
    }
}
