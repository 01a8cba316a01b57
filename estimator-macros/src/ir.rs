//! The checked model: the declaration plus bodies lowered to a small expression language. Expansion
//! runs only on this, so it never has to report a user error.

use crate::ast::{ModelDecl, Var};
use syn::{BinOp, Ident, LitFloat, LitInt, Path};

/// A model that passed every check.
pub struct Model {
    pub decl: ModelDecl,
    pub process: ProcessIr,
    pub observations: Vec<ObservationIr>,
    pub filters: Vec<FilterIr>,
}

/// Statement order of a body: `let` bindings and equations, each by index.
pub enum StmtIr {
    Let(usize),
    Assign(usize),
}

/// The process body: `lets[i]`, then one equation per state, in declaration order of the states.
pub struct ProcessIr {
    pub lets: Vec<(Ident, Ex)>,
    pub equations: Vec<Ex>,
    pub order: Vec<StmtIr>,
}

/// An observation body: `let` bindings and the outputs in the order written.
pub struct ObservationIr {
    pub lets: Vec<(Ident, Ex)>,
    pub outputs: Vec<(Var, Ex)>,
    pub order: Vec<StmtIr>,
}

/// A filter: the indices of the parameters it estimates.
pub struct FilterIr {
    pub estimated: Vec<usize>,
}

/// How a method takes its arguments.
#[derive(Clone, Copy, PartialEq)]
pub enum MethodKind {
    /// `x.sin()`: a `DualNum` method without arguments.
    Unary,
    /// `x.abs()`: a `Signed` method.
    Signed,
    /// `y.atan2(x)`: `DualNum` arguments.
    Dual(usize),
    /// `x.powi(2)`: an `i32` argument.
    Int,
    /// `x.powf(2.5)`: an `f64` constant argument.
    Const,
}

/// A body expression, generic over the scalar once expanded.
#[derive(Clone)]
pub enum Ex {
    Var(Ident),
    Const(Path),
    Float(LitFloat),
    Int(LitInt),
    Neg(Box<Ex>),
    Paren(Box<Ex>),
    Binary(Box<Ex>, BinOp, Box<Ex>),
    Method { receiver: Box<Ex>, method: Ident, kind: MethodKind, args: Vec<Ex> },
}
