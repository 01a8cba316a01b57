//! The single pendulum of the UW multi-arm pendulum benchmark (Kaheman et al., 2022), in the
//! authors' parametrisation: theta'' = -(k1 theta' - a1 g m1 sin(theta)) / (m1 a1^2 + I1), with
//! theta = pi hanging down. The viscous friction k1 is the unknown; the rest are the authors' values.
//!
//! The model is declared once, by a macro, so that [`unrolled`] holds the same model with its RK4
//! step differentiated as one expression (`#[jacobians(unrolled)]`), for the benchmark that
//! compares the two ways of differentiating an integrator.

macro_rules! pendulum {
    ($($jacobians:tt)*) => {
        estimator_core::model! {
            $($jacobians)*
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
    };
}

pendulum!();

/// The same pendulum, its RK4 step's Jacobian symbolic as one expression rather than composed
/// stage by stage.
pub mod unrolled {
    pendulum!(#[jacobians(unrolled)]);
}
