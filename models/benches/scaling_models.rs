//! Models for the scaling benchmark: the unicycle pose plus the positions of N landmarks as
//! augmented parameters (3 + 2N states), observed by range and bearing. The observed landmark is
//! chosen by one-hot data weights, so one observation model serves every landmark.
//! Written out for N = 1, 5, 10, 20 (the model language has no loops).

/// Pose plus 1 landmark position(s).
pub mod n1 {
    estimator_core::model! {
        pub model Landmarks {
            states { x, y, #[angle] phi }
            inputs { v, omega }
            params { l1x = 0.0, l1y = 0.0 }
            process(dt) {
                x = x + dt * v * phi.cos();
                y = y + dt * v * phi.sin();
                phi = phi + dt * omega;
            }
            observation RangeBearing(s1) {
                let xa = s1 * l1x;
                let ya = s1 * l1y;
                range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
                #[angle] bearing = (ya - y).atan2(xa - x) - phi;
            }
            filter SlamEkf estimates { l1x, l1y }
        }
    }
}

/// Pose plus 5 landmark position(s).
pub mod n5 {
    estimator_core::model! {
        pub model Landmarks {
            states { x, y, #[angle] phi }
            inputs { v, omega }
            params { l1x = 0.0, l1y = 0.0, l2x = 0.0, l2y = 0.0, l3x = 0.0, l3y = 0.0, l4x = 0.0, l4y = 0.0, l5x = 0.0, l5y = 0.0 }
            process(dt) {
                x = x + dt * v * phi.cos();
                y = y + dt * v * phi.sin();
                phi = phi + dt * omega;
            }
            observation RangeBearing(s1, s2, s3, s4, s5) {
                let xa = s1 * l1x + s2 * l2x + s3 * l3x + s4 * l4x + s5 * l5x;
                let ya = s1 * l1y + s2 * l2y + s3 * l3y + s4 * l4y + s5 * l5y;
                range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
                #[angle] bearing = (ya - y).atan2(xa - x) - phi;
            }
            filter SlamEkf estimates { l1x, l1y, l2x, l2y, l3x, l3y, l4x, l4y, l5x, l5y }
        }
    }
}

/// Pose plus 10 landmark position(s).
pub mod n10 {
    estimator_core::model! {
        pub model Landmarks {
            states { x, y, #[angle] phi }
            inputs { v, omega }
            params { l1x = 0.0, l1y = 0.0, l2x = 0.0, l2y = 0.0, l3x = 0.0, l3y = 0.0, l4x = 0.0, l4y = 0.0, l5x = 0.0, l5y = 0.0, l6x = 0.0, l6y = 0.0, l7x = 0.0, l7y = 0.0, l8x = 0.0, l8y = 0.0, l9x = 0.0, l9y = 0.0, l10x = 0.0, l10y = 0.0 }
            process(dt) {
                x = x + dt * v * phi.cos();
                y = y + dt * v * phi.sin();
                phi = phi + dt * omega;
            }
            observation RangeBearing(s1, s2, s3, s4, s5, s6, s7, s8, s9, s10) {
                let xa = s1 * l1x + s2 * l2x + s3 * l3x + s4 * l4x + s5 * l5x + s6 * l6x + s7 * l7x + s8 * l8x + s9 * l9x + s10 * l10x;
                let ya = s1 * l1y + s2 * l2y + s3 * l3y + s4 * l4y + s5 * l5y + s6 * l6y + s7 * l7y + s8 * l8y + s9 * l9y + s10 * l10y;
                range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
                #[angle] bearing = (ya - y).atan2(xa - x) - phi;
            }
            filter SlamEkf estimates { l1x, l1y, l2x, l2y, l3x, l3y, l4x, l4y, l5x, l5y, l6x, l6y, l7x, l7y, l8x, l8y, l9x, l9y, l10x, l10y }
        }
    }
}

/// Pose plus 20 landmark position(s).
pub mod n20 {
    estimator_core::model! {
        pub model Landmarks {
            states { x, y, #[angle] phi }
            inputs { v, omega }
            params { l1x = 0.0, l1y = 0.0, l2x = 0.0, l2y = 0.0, l3x = 0.0, l3y = 0.0, l4x = 0.0, l4y = 0.0, l5x = 0.0, l5y = 0.0, l6x = 0.0, l6y = 0.0, l7x = 0.0, l7y = 0.0, l8x = 0.0, l8y = 0.0, l9x = 0.0, l9y = 0.0, l10x = 0.0, l10y = 0.0, l11x = 0.0, l11y = 0.0, l12x = 0.0, l12y = 0.0, l13x = 0.0, l13y = 0.0, l14x = 0.0, l14y = 0.0, l15x = 0.0, l15y = 0.0, l16x = 0.0, l16y = 0.0, l17x = 0.0, l17y = 0.0, l18x = 0.0, l18y = 0.0, l19x = 0.0, l19y = 0.0, l20x = 0.0, l20y = 0.0 }
            process(dt) {
                x = x + dt * v * phi.cos();
                y = y + dt * v * phi.sin();
                phi = phi + dt * omega;
            }
            observation RangeBearing(s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, s12, s13, s14, s15, s16, s17, s18, s19, s20) {
                let xa = s1 * l1x + s2 * l2x + s3 * l3x + s4 * l4x + s5 * l5x + s6 * l6x + s7 * l7x + s8 * l8x + s9 * l9x + s10 * l10x + s11 * l11x + s12 * l12x + s13 * l13x + s14 * l14x + s15 * l15x + s16 * l16x + s17 * l17x + s18 * l18x + s19 * l19x + s20 * l20x;
                let ya = s1 * l1y + s2 * l2y + s3 * l3y + s4 * l4y + s5 * l5y + s6 * l6y + s7 * l7y + s8 * l8y + s9 * l9y + s10 * l10y + s11 * l11y + s12 * l12y + s13 * l13y + s14 * l14y + s15 * l15y + s16 * l16y + s17 * l17y + s18 * l18y + s19 * l19y + s20 * l20y;
                range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
                #[angle] bearing = (ya - y).atan2(xa - x) - phi;
            }
            filter SlamEkf estimates { l1x, l1y, l2x, l2y, l3x, l3y, l4x, l4y, l5x, l5y, l6x, l6y, l7x, l7y, l8x, l8y, l9x, l9y, l10x, l10y, l11x, l11y, l12x, l12y, l13x, l13y, l14x, l14y, l15x, l15y, l16x, l16y, l17x, l17y, l18x, l18y, l19x, l19y, l20x, l20y }
        }
    }
}
