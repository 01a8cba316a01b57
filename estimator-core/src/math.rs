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

/// `num_traits::Signed::signum`: 0 at 0, unlike `f64::signum`.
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

#[cfg(all(test, feature = "std"))]
mod tests {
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
