//! Angle wrapping. States and outputs marked `#[angle]` live on the circle; the filter keeps them in
//! the half-open interval (-pi, pi] so that innovations and errors are the short way round.

use core::f64::consts::{PI, TAU};

/// Wraps an angle to (-pi, pi].
///
/// ```
/// use estimator_core::wrap_angle;
/// use std::f64::consts::PI;
/// assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
/// assert_eq!(wrap_angle(-PI), PI);
/// assert_eq!(wrap_angle(PI), PI);
/// ```
pub fn wrap_angle(a: f64) -> f64 {
    if a > -PI && a <= PI {
        return a;
    }
    // pi - [0, 2pi) is (-pi, pi]; rem_euclid can round up to exactly TAU, hence the second guard.
    let w = PI - rem_euclid(PI - a, TAU);
    if w <= -PI { w + TAU } else { w }
}

/// Wraps to (-pi, pi] the components of `v` that `angles` marks.
/// In any [`KernelScalar`](crate::KernelScalar): a dual number's derivatives are kept.
pub fn wrap_angles<S: crate::KernelScalar, const K: usize>(v: &mut nalgebra::SVector<S, K>, angles: &[bool; K]) {
    for (a, &is_angle) in v.iter_mut().zip(angles) {
        if is_angle {
            *a = a.wrapped();
        }
    }
}

/// `f64::rem_euclid`, which needs `std`; without it, [`rem_euclid_fmod`].
fn rem_euclid(a: f64, b: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        a.rem_euclid(b)
    }
    #[cfg(not(feature = "std"))]
    {
        rem_euclid_fmod(a, b)
    }
}

/// `f64::rem_euclid` from libm's `fmod`, as the standard library computes it (for b > 0).
#[cfg_attr(feature = "std", allow(dead_code))]
fn rem_euclid_fmod(a: f64, b: f64) -> f64 {
    let r = libm::fmod(a, b);
    if r < 0.0 { r + b } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrapping_lands_in_half_open_interval_and_keeps_the_angle() {
        for i in -2000..2000 {
            let a = i as f64 * 0.0137 * PI;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            let turns = (a - w) / TAU;
            assert!((turns - turns.round()).abs() < 1e-9, "{a} -> {w} is not a whole number of turns away");
        }
    }

    /// An angle already in (-pi, pi] comes back bit for bit: the remainder would round a tiny
    /// angle to zero and move others by an ulp.
    #[test]
    fn an_angle_in_range_is_returned_as_it_is() {
        for a in [1e-20, -1e-20, 0.1, -3.0, 3.1, PI, f64::from_bits((-PI).to_bits() - 1)] {
            assert_eq!(wrap_angle(a).to_bits(), a.to_bits(), "{a}");
        }
    }

    /// The `no_std` remainder equals the standard library's on both sides of every wrap.
    #[test]
    fn rem_euclid_from_fmod_is_the_standard_one() {
        for a in [-1e6, -7.0, -TAU, -PI, -1e-300, -0.0, 0.0, 1e-300, 3.0, TAU, 1e6, 12345.678] {
            assert_eq!(rem_euclid_fmod(a, TAU).to_bits(), a.rem_euclid(TAU).to_bits(), "{a}");
        }
    }
}
