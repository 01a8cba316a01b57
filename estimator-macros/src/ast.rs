//! The syntax tree of a model declaration, as parsed. Every name keeps its span so that the checks
//! can point at the offending token. Bodies hold raw `syn` expressions; `check` lowers them.

use syn::{Attribute, Expr, Ident, Visibility};

/// A whole `model Name { ... }` declaration.
pub struct ModelDecl {
    pub docs: Vec<Attribute>,
    pub vis: Visibility,
    pub name: Ident,
    /// `#[jacobians(...)]`: how the generated code takes its Jacobians.
    pub jacobians: Jacobians,
    pub states: Vec<Var>,
    /// Every vector `b[3]` and rotation `#[rotation] q` declared, with the names it stands for.
    pub vectors: Vec<VectorGroup>,
    pub inputs: Vec<Var>,
    pub params: Vec<Param>,
    pub process: Option<Process>,
    pub observations: Vec<ObservationDecl>,
    pub filters: Vec<FilterDecl>,
}

impl ModelDecl {
    /// The unit-quaternion states, `#[rotation] q`: each name as written and the index of its q_w
    /// among the states (q_x, q_y, q_z follow it).
    pub fn rotations(&self) -> impl Iterator<Item = (&Ident, usize)> {
        self.vectors.iter().filter(|g| g.rotation).filter_map(|g| {
            let start = self.states.iter().position(|s| s.name == g.components[0])?;
            Some((&g.name, start))
        })
    }
}

/// How the generated linearisations take their derivatives.
#[derive(Clone, Copy, PartialEq)]
pub enum Jacobians {
    /// Symbolic, at compile time; a continuous model's stages composed numerically (the default).
    Symbolic,
    /// Symbolic, with a continuous model's integrator step unrolled into one expression.
    Unrolled,
    /// Dual numbers at run time.
    Autodiff,
}

/// A vector declaration `b[3]`: its name as written and the components it stands for, `b_x, b_y, b_z`.
pub struct VectorGroup {
    pub name: Ident,
    pub components: Vec<Ident>,
    /// Declared among the parameters (the only vectors a filter can estimate).
    pub param: bool,
    /// A `#[rotation]`: its components are q_w, q_x, q_y, q_z.
    pub rotation: bool,
}

/// A declared state, input, parameter or output name with its attributes.
pub struct Var {
    pub docs: Vec<Attribute>,
    pub name: Ident,
    /// `#[angle]`, with the attribute kept to report misuse at it.
    pub angle: Option<Attribute>,
    /// `#[positive]` on an observation output (a range): a measurement that is not positive is
    /// refused. Kept to report misuse at it.
    pub positive: Option<Attribute>,
}

/// A parameter and its nominal value.
pub struct Param {
    pub var: Var,
    pub nominal: Expr,
    /// `#[positive]` or `#[bounded(lo, hi)]`: how a filter that estimates it holds it.
    pub domain: Option<Domain>,
}

/// The domain of a parameter, which the filter keeps its estimate inside.
#[derive(Clone, Copy)]
pub enum Domain {
    /// `#[positive]`: estimated as ln k.
    Positive,
    /// `#[bounded(lo, hi)]`: estimated as ln((k - lo) / (hi - k)).
    Bounded(f64, f64),
}

/// How the process model is given.
pub enum Discretisation {
    /// `process(dt) { x = ...; }`: assignments give x(k+1); `dt` names the sample time.
    Discrete { dt: Ident },
    /// `dynamics(euler) { x = ...; }`: assignments give dx/dt.
    Euler,
    /// `dynamics(rk4) { x = ...; }`: assignments give dx/dt.
    Rk4,
}

/// The process model block.
pub struct Process {
    pub kind: Discretisation,
    pub body: Vec<Stmt>,
}

/// One statement of a body.
#[allow(clippy::large_enum_variant)] // a parse tree, built once per macro call
pub enum Stmt {
    /// `let name = expr;`
    Let { attrs: Vec<Attribute>, name: Ident, expr: Box<Expr> },
    /// `target = expr;`, optionally with `#[angle]` (outputs only).
    Assign { target: Var, expr: Box<Expr> },
}

/// `observation Name(data, ...) { output = ...; }`
pub struct ObservationDecl {
    pub docs: Vec<Attribute>,
    pub name: Ident,
    pub data: Vec<Ident>,
    pub body: Vec<Stmt>,
}

/// `filter Name estimates { param, ... }`
pub struct FilterDecl {
    pub docs: Vec<Attribute>,
    pub name: Ident,
    pub estimates: Vec<Ident>,
}
