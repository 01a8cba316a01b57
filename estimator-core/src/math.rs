//! The `f64` functions of the model language, for the straight-line code `model!` generates.
//! Each computes exactly what the generic equations compute at `f64` (num-dual's `DualNum` for
//! `f64` is the standard library's function), so the symbolic filter's mean is the model's own.
//! Without `std` they come from `libm`.

#![allow(missing_docs)]

macro_rules! unary {
    ($($name:ident => $libm:ident),* $(,)?) => {$(
        #[inline(always)]
        pub fn $name(x: f64) -> f64 {
            #[cfg(feature = "std")]
            { f64::$name(x) }
            #[cfg(not(feature = "std"))]
            { libm::$libm(x) }
        }
    )*};
}

unary!(
    sin => sin, cos => cos, tan => tan, asin => asin, acos => acos, atan => atan,
    sinh => sinh, cosh => cosh, tanh => tanh, asinh => asinh, acosh => acosh, atanh => atanh,
    sqrt => sqrt, cbrt => cbrt, exp => exp, exp2 => exp2, exp_m1 => expm1, ln => log,
    log2 => log2, log10 => log10, ln_1p => log1p,
);

/// Functions of two arguments, the same way.
macro_rules! binary {
    ($($name:ident => $libm:ident),* $(,)?) => {$(
        #[inline(always)]
        pub fn $name(x: f64, y: f64) -> f64 {
            #[cfg(feature = "std")]
            { f64::$name(x, y) }
            #[cfg(not(feature = "std"))]
            { libm::$libm(x, y) }
        }
    )*};
}

binary!(atan2 => atan2, powf => pow);

#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    #[cfg(feature = "std")]
    {
        f64::sin_cos(x)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sincos(x)
    }
}

#[inline(always)]
pub fn recip(x: f64) -> f64 {
    1.0 / x
}

/// `num_traits::Signed::abs`, as the generic equations use.
#[inline(always)]
pub fn abs(x: f64) -> f64 {
    num_traits::Signed::abs(&x)
}

/// `num_traits::Signed::signum`, as the generic equations use (the derivative of `abs`): the sign
/// bit's +-1, so 1 at +0 and -1 at -0, as `f64::signum`; NaN at NaN.
#[inline(always)]
pub fn signum(x: f64) -> f64 {
    num_traits::Signed::signum(&x)
}

/// x^n for a variable n: `powf`, as num-dual computes it for `f64`.
#[inline(always)]
pub fn powd(x: f64, n: f64) -> f64 {
    powf(x, n)
}

#[inline(always)]
pub fn log(x: f64, base: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        f64::log(x, base)
    }
    #[cfg(not(feature = "std"))]
    {
        ln(x) / ln(base)
    }
}

#[inline(always)]
pub fn mul_add(x: f64, a: f64, b: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        f64::mul_add(x, a, b)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::fma(x, a, b)
    }
}

#[inline(always)]
pub fn powi(x: f64, n: i32) -> f64 {
    #[cfg(feature = "std")]
    {
        f64::powi(x, n)
    }
    #[cfg(not(feature = "std"))]
    {
        powi_by_squaring(x, n)
    }
}

/// Repeated squaring, then one reciprocal for a negative n, as compiler-rt's __powidf2 (behind
/// the standard library's powi) does: the `no_std` powi, tested against `f64::powi`.
#[cfg_attr(feature = "std", allow(dead_code))]
fn powi_by_squaring(x: f64, n: i32) -> f64 {
    let (mut base, mut k, mut acc) = (x, n.unsigned_abs(), 1.0);
    while k > 0 {
        if k & 1 == 1 {
            acc *= base;
        }
        base *= base;
        k >>= 1;
    }
    if n < 0 { 1.0 / acc } else { acc }
}

/// The methods of the model language on a scalar, as num-dual's `DualNum` names them: without
/// `std` (and dual numbers) the generated generic equations call these, at `f64`.
#[cfg(not(feature = "std"))]
pub trait Scalar: Sized {
    fn re(&self) -> f64;
    fn sin(&self) -> Self;
    fn cos(&self) -> Self;
    fn sin_cos(&self) -> (Self, Self);
    fn tan(&self) -> Self;
    fn asin(&self) -> Self;
    fn acos(&self) -> Self;
    fn atan(&self) -> Self;
    fn sinh(&self) -> Self;
    fn cosh(&self) -> Self;
    fn tanh(&self) -> Self;
    fn asinh(&self) -> Self;
    fn acosh(&self) -> Self;
    fn atanh(&self) -> Self;
    fn sqrt(&self) -> Self;
    fn cbrt(&self) -> Self;
    fn exp(&self) -> Self;
    fn exp2(&self) -> Self;
    fn exp_m1(&self) -> Self;
    fn ln(&self) -> Self;
    fn log2(&self) -> Self;
    fn log10(&self) -> Self;
    fn ln_1p(&self) -> Self;
    fn recip(&self) -> Self;
    fn powi(&self, n: i32) -> Self;
    fn powf(&self, n: f64) -> Self;
    fn powd(&self, n: Self) -> Self;
    fn log(&self, base: f64) -> Self;
    fn mul_add(&self, a: Self, b: Self) -> Self;
}

#[cfg(not(feature = "std"))]
macro_rules! scalar_unary {
    ($($name:ident),*) => {$( fn $name(&self) -> f64 { $name(*self) } )*};
}

#[cfg(not(feature = "std"))]
impl Scalar for f64 {
    fn re(&self) -> f64 {
        *self
    }
    scalar_unary!(
        sin, cos, tan, asin, acos, atan, sinh, cosh, tanh, asinh, acosh, atanh, sqrt, cbrt, exp, exp2, exp_m1, ln,
        log2, log10, ln_1p, recip
    );
    fn sin_cos(&self) -> (f64, f64) {
        sin_cos(*self)
    }
    fn powi(&self, n: i32) -> f64 {
        powi(*self, n)
    }
    fn powf(&self, n: f64) -> f64 {
        powf(*self, n)
    }
    fn powd(&self, n: f64) -> f64 {
        powd(*self, n)
    }
    fn log(&self, base: f64) -> f64 {
        log(*self, base)
    }
    fn mul_add(&self, a: f64, b: f64) -> f64 {
        mul_add(*self, a, b)
    }
}

#[cfg(test)]
#[cfg(feature = "std")]
mod tests {
    use num_dual::DualNum;

    /// Bit for bit, or both NaN.
    fn same(ours: f64, theirs: f64) -> bool {
        ours.to_bits() == theirs.to_bits() || (ours.is_nan() && theirs.is_nan())
    }

    /// Every function of the model language gives what num-dual's `DualNum` gives at `f64`, which
    /// the generic equations (and so the dual-number filter) compute: the symbolic filter's mean is
    /// the model's own, in and outside each function's domain.
    #[test]
    fn each_function_is_num_duals_at_f64() {
        type Unary = (&'static str, fn(f64) -> f64, fn(&f64) -> f64);
        let unary: [Unary; 24] = [
            ("sin", super::sin, DualNum::sin),
            ("cos", super::cos, DualNum::cos),
            ("tan", super::tan, DualNum::tan),
            ("asin", super::asin, DualNum::asin),
            ("acos", super::acos, DualNum::acos),
            ("atan", super::atan, DualNum::atan),
            ("sinh", super::sinh, DualNum::sinh),
            ("cosh", super::cosh, DualNum::cosh),
            ("tanh", super::tanh, DualNum::tanh),
            ("asinh", super::asinh, DualNum::asinh),
            ("acosh", super::acosh, DualNum::acosh),
            ("atanh", super::atanh, DualNum::atanh),
            ("sqrt", super::sqrt, DualNum::sqrt),
            ("cbrt", super::cbrt, DualNum::cbrt),
            ("exp", super::exp, DualNum::exp),
            ("exp2", super::exp2, DualNum::exp2),
            ("exp_m1", super::exp_m1, DualNum::exp_m1),
            ("ln", super::ln, DualNum::ln),
            ("log2", super::log2, DualNum::log2),
            ("log10", super::log10, DualNum::log10),
            ("ln_1p", super::ln_1p, DualNum::ln_1p),
            ("recip", super::recip, DualNum::recip),
            ("abs", super::abs, |x| num_traits::Signed::abs(x)),
            ("signum", super::signum, |x| num_traits::Signed::signum(x)),
        ];
        let points = [0.0, -0.0, 0.3, -0.7, 1.5, -2.25, 4.0, 1e-3, 30.0];
        for (name, ours, theirs) in unary {
            for x in points {
                assert!(same(ours(x), theirs(&x)), "{name}({x}): {} against {}", ours(x), theirs(&x));
            }
        }
        for x in points {
            let (s, c) = super::sin_cos(x);
            let (ds, dc) = DualNum::sin_cos(&x);
            assert!(same(s, ds) && same(c, dc), "sin_cos({x})");
            for y in [0.5, -1.25, 2.0, 3.0] {
                assert!(same(super::atan2(x, y), x.atan2(y)), "atan2({x}, {y})");
                assert!(same(super::powf(x, y), DualNum::powf(&x, y)), "powf({x}, {y})");
                assert!(same(super::powd(x, y), DualNum::powd(&x, y)), "powd({x}, {y})");
                assert!(same(super::log(x, y), DualNum::log(&x, y)), "log({x}, {y})");
                assert!(same(super::mul_add(x, y, 0.1), DualNum::mul_add(&x, y, 0.1)), "mul_add({x}, {y})");
            }
            for n in [-3, -1, 0, 1, 2, 5] {
                assert!(same(super::powi(x, n), DualNum::powi(&x, n)), "powi({x}, {n})");
            }
        }
        // At zero: the sign bit's signum (abs's derivative on each side), the reciprocal infinite.
        assert_eq!((super::signum(0.0), super::signum(-0.0), super::recip(0.0)), (1.0, -1.0, f64::INFINITY));
        assert!(super::signum(f64::NAN).is_nan());
    }

    /// The `no_std` powi gives the standard library's result bit for bit.
    #[test]
    fn powi_by_squaring_is_the_standard_powi() {
        for x in [0.0, -0.0, 1.0, -1.5, 0.3, 7.25, 1e-3, 1e10, f64::INFINITY, -2.0] {
            for n in -12..=12 {
                let (ours, std) = (super::powi_by_squaring(x, n), f64::powi(x, n));
                assert!(ours == std || (ours.is_nan() && std.is_nan()), "{x}^{n}: {ours} vs {std}");
            }
        }
    }
}

/// The `no_std` path (libm) on the host, against the standard library's functions:
/// `cargo test -p estimator-core --no-default-features --lib` (CI runs it).
#[cfg(test)]
#[cfg(not(feature = "std"))]
mod no_std_tests {
    extern crate std;
    use super::Scalar;

    /// Within a few units in the last place (libm and the platform's libm may round apart), or
    /// both NaN.
    fn close(ours: f64, theirs: f64) -> bool {
        ours == theirs
            || (ours - theirs).abs() <= 4.0 * f64::EPSILON * theirs.abs()
            || (ours.is_nan() && theirs.is_nan())
    }

    #[test]
    fn libm_gives_the_standard_functions() {
        type Unary = (&'static str, fn(f64) -> f64, fn(f64) -> f64);
        let unary: [Unary; 22] = [
            ("sin", super::sin, f64::sin),
            ("cos", super::cos, f64::cos),
            ("tan", super::tan, f64::tan),
            ("asin", super::asin, f64::asin),
            ("acos", super::acos, f64::acos),
            ("atan", super::atan, f64::atan),
            ("sinh", super::sinh, f64::sinh),
            ("cosh", super::cosh, f64::cosh),
            ("tanh", super::tanh, f64::tanh),
            ("asinh", super::asinh, f64::asinh),
            ("acosh", super::acosh, f64::acosh),
            ("atanh", super::atanh, f64::atanh),
            ("sqrt", super::sqrt, f64::sqrt),
            ("cbrt", super::cbrt, f64::cbrt),
            ("exp", super::exp, f64::exp),
            ("exp2", super::exp2, f64::exp2),
            ("exp_m1", super::exp_m1, f64::exp_m1),
            ("ln", super::ln, f64::ln),
            ("log2", super::log2, f64::log2),
            ("log10", super::log10, f64::log10),
            ("ln_1p", super::ln_1p, f64::ln_1p),
            ("recip", super::recip, f64::recip),
        ];
        let points = [0.0, -0.0, 0.3, -0.7, 1.5, -2.25, 4.0, 1e-3, 30.0];
        for (name, ours, theirs) in unary {
            for x in points {
                assert!(close(ours(x), theirs(x)), "{name}({x}): {} against {}", ours(x), theirs(x));
            }
        }
        for x in points {
            let (s, c) = super::sin_cos(x);
            assert!(close(s, x.sin()) && close(c, x.cos()), "sin_cos({x})");
            assert_eq!((super::abs(x), super::signum(x)), (x.abs(), x.signum()), "abs, signum({x})");
            for y in [0.5, -1.25, 2.0, 3.0] {
                assert!(close(super::atan2(x, y), x.atan2(y)), "atan2({x}, {y})");
                assert!(close(super::powf(x, y), x.powf(y)), "powf({x}, {y})");
                assert!(close(super::powd(x, y), x.powf(y)), "powd({x}, {y})");
                assert!(close(super::log(x, y), x.log(y)), "log({x}, {y})");
                assert!(close(super::mul_add(x, y, 0.1), x.mul_add(y, 0.1)), "mul_add({x}, {y})");
            }
            for n in [-3, -1, 0, 1, 2, 5] {
                assert_eq!(super::powi(x, n), x.powi(n), "powi({x}, {n})");
            }
        }
    }

    /// The scalar methods the generated generic equations call are the free functions.
    #[test]
    fn the_scalar_methods_are_the_functions() {
        for x in [0.3, 0.7, 1.5, 4.0] {
            assert_eq!(Scalar::re(&x), x);
            assert_eq!((Scalar::sin(&x), Scalar::ln_1p(&x)), (super::sin(x), super::ln_1p(x)));
            assert_eq!(Scalar::sin_cos(&x), super::sin_cos(x));
            assert_eq!(Scalar::powi(&x, 3), super::powi(x, 3));
            assert_eq!(Scalar::powf(&x, 0.5), super::powf(x, 0.5));
            assert_eq!(Scalar::powd(&x, 2.5), super::powd(x, 2.5));
            assert_eq!(Scalar::log(&x, 3.0), super::log(x, 3.0));
            assert_eq!(Scalar::mul_add(&x, 2.0, 0.1), super::mul_add(x, 2.0, 0.1));
        }
    }
}
