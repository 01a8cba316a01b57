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
                    /// Arm angle; pi hangs down \[rad\].
                    #[angle] theta,
                    /// Angular rate [rad/s].
                    omega,
                }
                params {
                    /// Viscous friction [N m s / rad].
                    k1 = 2.2394e-4,
                    /// Distance from the pivot to the centre of mass \[m\].
                    a1 = 0.14775490106282646,
                    /// Mass \[kg\].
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
                /// Angle and rate, the parameters known: the filter a batch fit runs.
                filter AngleEkf estimates {}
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

/// The pendulum with Coulomb friction beside the viscous: a torque c1 against the motion,
/// smoothed over 0.01 rad/s (tanh) so that the model stays differentiable at rest. For the batch
/// comparison of friction models on the same recording (AIC, BIC, innovation whiteness).
pub mod coulomb {
    estimator_core::model! {
        /// A physical pendulum with viscous friction k1 and Coulomb friction c1.
        pub model CoulombPendulum {
            states {
                /// Arm angle; pi hangs down \[rad\].
                #[angle] theta,
                /// Angular rate [rad/s].
                omega,
            }
            params {
                /// Viscous friction [N m s / rad].
                k1 = 2.2394e-4,
                /// Coulomb friction torque [N m].
                c1 = 0.0,
                /// Distance from the pivot to the centre of mass \[m\].
                a1 = 0.14775490106282646,
                /// Mass \[kg\].
                m1 = 0.1475845717930773,
                /// Inertia about the centre of mass [kg m^2].
                i1 = 0.00010911850520768577,
                /// Gravity [m/s^2].
                g = 9.81,
            }
            dynamics(rk4) {
                theta = omega;
                omega = -(k1 * omega + c1 * (omega / 0.01).tanh() - a1 * g * m1 * theta.sin()) / (m1 * a1 * a1 + i1);
            }
            /// The arm's encoder.
            observation Encoder() {
                #[angle] angle = theta;
            }
            /// Angle, rate and both frictions.
            filter FrictionsEkf estimates { k1, c1 }
            /// Angle and rate, the parameters known: the filter a batch fit runs.
            filter AngleEkf estimates {}
        }
    }
}
