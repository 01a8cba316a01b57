//! The `model!` macro of `estimator-core`. Use it through `estimator_core::model!`.
//!
//! The pipeline is `parse` (syntax) -> `check` (meaning, every error at its token, lowered to `ir`)
//! -> `expand` (code, never fails).

mod ast;
mod check;
mod expand;
mod ir;
#[cfg(test)]
mod lowering_tests;
mod parse;
mod symbolic;
#[cfg(test)]
mod test_support;
#[cfg(test)]
mod ui_cases;

use proc_macro::TokenStream;

/// Declares a model once and generates typed structs and augmented Extended Kalman Filters for it.
///
/// # Grammar
///
/// The one grammar of the model language, which `docs/model-language.md` links to:
///
#[doc = include_str!("grammar.md")]
///
/// # Generated items, for `model Unicycle` with `observation RangeBearing` and `filter BiasEkf`
///
/// - `Unicycle`: the model (implements `estimator_core::Model`);
/// - `UnicycleState`, `UnicycleInput`, `UnicycleParams` (`Default` = nominal values): named `f64`
///   fields, index constants such as `UnicycleState::PHI` and `DIM`;
/// - `RangeBearing` (the measurement, one field per output) and `RangeBearingData`;
/// - `UnicycleNoise`: one field per observation, holding its standard deviations;
/// - `BiasEkf` (an `estimator_core::Ekf`), `BiasEkfInit`, `BiasEkfAugmented` (states then
///   estimated parameters, by name) and `BiasEkfSpec`.
///
/// # Example
///
/// ```ignore
/// estimator_core::model! {
///     /// Unicycle platform; the gyro reads omega + b; the lidar sits d ahead of the axle.
///     pub model Unicycle {
///         states { x, y, #[angle] phi }
///         inputs { v, omega }
///         params { b = 0.0, d = 0.0 }
///         process(dt) {
///             x = x + dt * v * phi.cos();
///             y = y + dt * v * phi.sin();
///             phi = phi + dt * (omega - b);
///         }
///         observation RangeBearing(xa, ya) {
///             let xs = x + d * phi.cos();
///             let ys = y + d * phi.sin();
///             range = ((xa - xs).powi(2) + (ya - ys).powi(2)).sqrt();
///             #[angle] bearing = (ya - ys).atan2(xa - xs) - phi;
///         }
///         filter PoseEkf estimates {}
///         filter BiasEkf estimates { b }
///         filter BiasOffsetEkf estimates { b, d }
///     }
/// }
/// ```
#[proc_macro]
pub fn model(input: TokenStream) -> TokenStream {
    let decl = syn::parse_macro_input!(input as ast::ModelDecl);
    match check::check(decl) {
        Ok(model) => expand::expand(&model).into(),
        Err(err) => err.to_compile_error().into(),
    }
}
