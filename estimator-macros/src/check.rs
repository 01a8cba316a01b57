//! Checks: the meaning of a parsed model. Each rule is one function; errors are collected in a
//! `Ctxt` and reported together, each at the offending token. The bodies are lowered to the small
//! expression language of `ir`, so that expansion only ever sees a valid model.

use crate::ast::*;
use crate::ir::*;
use std::collections::HashMap;
use syn::spanned::Spanned;
use syn::{BinOp, Expr, Ident, Lit, UnOp};

/// Collects errors so that one run reports every mistake, each at its own token.
#[derive(Default)]
pub struct Ctxt {
    errors: Vec<syn::Error>,
    /// The model's vectors and rotations, `(name, components)`, so that a body reading `w` or
    /// `q.x` is told the component names it means.
    vectors: Vec<(String, Vec<String>)>,
}

impl Ctxt {
    pub fn error(&mut self, span: proc_macro2::Span, msg: impl std::fmt::Display) {
        self.errors.push(syn::Error::new(span, msg));
    }

    pub fn error_spanned(&mut self, tokens: &dyn quote::ToTokens, msg: impl std::fmt::Display) {
        self.errors.push(syn::Error::new_spanned(tokens.to_token_stream(), msg));
    }

    /// The components of vector or rotation `name`, listed for a message.
    fn components(&self, name: &str) -> Option<String> {
        self.vectors.iter().find(|(n, _)| n == name).map(|(_, c)| c.join(", "))
    }

    pub fn finish(self) -> Result<(), syn::Error> {
        let mut errors = self.errors.into_iter();
        match errors.next() {
            None => Ok(()),
            Some(mut first) => {
                first.extend(errors);
                Err(first)
            }
        }
    }
}

/// What a name in a body refers to.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Kind {
    State,
    Input,
    Param,
    Data,
    SampleTime,
    Local,
    /// An observation's output, in that observation's scope after it is assigned.
    Output,
    /// A `let` name of the body, before its `let`.
    LaterLet,
}

impl Kind {
    fn describe(self) -> &'static str {
        match self {
            Kind::State => "a state",
            Kind::Input => "an input",
            Kind::Param => "a parameter",
            Kind::Data => "a per-measurement datum",
            Kind::SampleTime => "the sample time",
            Kind::Local => "a `let` binding",
            Kind::Output => "an output of this observation",
            Kind::LaterLet => "a `let` binding further down",
        }
    }
}

/// Checks the whole model and lowers it; `Err` carries every error found.
pub fn check(model: ModelDecl) -> syn::Result<Model> {
    let mut cx = Ctxt::default();
    if is_empty(&model) {
        cx.error(
            model.name.span(),
            format!(
                "model `{}` is empty; declare its `states`, `inputs`, `params`, a `process` and its `observation`s",
                model.name
            ),
        );
        return Err(cx.finish().expect_err("one error"));
    }
    check_not_empty(&mut cx, &model);
    cx.vectors = model
        .vectors
        .iter()
        .map(|g| (g.name.to_string(), g.components.iter().map(|c| c.to_string()).collect()))
        .collect();
    let mut globals = HashMap::new();
    declare_unique(&mut cx, &mut globals, model.states.iter().map(|v| &v.name), Kind::State);
    declare_unique(&mut cx, &mut globals, model.inputs.iter().map(|v| &v.name), Kind::Input);
    declare_unique(&mut cx, &mut globals, model.params.iter().map(|p| &p.var.name), Kind::Param);
    check_angle_attrs(&mut cx, &model);
    check_type_names(&mut cx, &model);
    check_snake_case(&mut cx, &model);
    check_nominal_values(&mut cx, &model);

    let process = match &model.process {
        Some(process) => Some(lower_process(&mut cx, &model, &globals, process)),
        None => {
            cx.error(
                model.name.span(),
                format!(
                    "model `{}` has no process model; add `process(dt) {{ ... }}` or `dynamics(rk4) {{ ... }}`",
                    model.name
                ),
            );
            None
        }
    };
    let observations: Vec<ObservationIr> =
        model.observations.iter().map(|o| lower_observation(&mut cx, &globals, o)).collect();
    let filters: Vec<FilterIr> = model.filters.iter().map(|f| lower_filter(&mut cx, &model, &globals, f)).collect();
    cx.finish()?;
    let process = process.expect("checked");
    check_estimates_are_read(&model, &process, &observations)?;
    Ok(Model { decl: model, process, observations, filters })
}

/// `model M { }`: nothing declared at all is one mistake, not one per missing section.
fn is_empty(model: &ModelDecl) -> bool {
    model.states.is_empty() && model.process.is_none() && model.observations.is_empty() && model.filters.is_empty()
}

/// `model M { inputs { v } ... }`: a model needs at least one state.
fn check_not_empty(cx: &mut Ctxt, model: &ModelDecl) {
    if model.states.is_empty() {
        cx.error(model.name.span(), format!("model `{}` declares no states; add `states {{ ... }}`", model.name));
    }
}

/// `states { x, x }`, `inputs { x }`: every name is declared once across states, inputs and parameters.
fn declare_unique<'a>(
    cx: &mut Ctxt,
    scope: &mut HashMap<String, Kind>,
    names: impl Iterator<Item = &'a Ident>,
    kind: Kind,
) {
    for name in names {
        match scope.get(&name.to_string()) {
            Some(Kind::LaterLet) => {
                scope.insert(name.to_string(), kind);
            }
            Some(prev) => {
                cx.error(name.span(), format!("duplicate name `{name}`: already declared as {}", prev.describe()))
            }
            None => {
                scope.insert(name.to_string(), kind);
            }
        }
    }
}

/// `inputs { #[angle] v }`: only states, parameters and observation outputs can be angles.
fn check_angle_attrs(cx: &mut Ctxt, model: &ModelDecl) {
    for input in &model.inputs {
        if let Some(attr) = &input.angle {
            cx.error(attr.span(), "`#[angle]` applies to states, parameters and observation outputs, not to inputs");
        }
    }
}

/// `params { Kt = 1.0 }`: a body names its values in lower case; an upper-case name there is
/// read by Rust as a constant of the user's crate (a pattern, not a binding), which fails far
/// from the declaration when such a constant exists.
fn check_snake_case(cx: &mut Ctxt, model: &ModelDecl) {
    let lets = |body: &[Stmt]| -> Vec<Ident> {
        body.iter().filter_map(|s| if let Stmt::Let { name, .. } = s { Some(name.clone()) } else { None }).collect()
    };
    let mut names: Vec<(Ident, &'static str)> = Vec::new();
    names.extend(model.states.iter().map(|v| (v.name.clone(), "state")));
    names.extend(model.inputs.iter().map(|v| (v.name.clone(), "input")));
    names.extend(model.params.iter().map(|p| (p.var.name.clone(), "parameter")));
    if let Some(process) = &model.process {
        names.extend(lets(&process.body).into_iter().map(|n| (n, "`let` binding")));
    }
    for obs in &model.observations {
        names.extend(obs.data.iter().map(|d| (d.clone(), "observation datum")));
        names.extend(lets(&obs.body).into_iter().map(|n| (n, "`let` binding")));
        for stmt in &obs.body {
            if let Stmt::Assign { target, .. } = stmt {
                names.push((target.name.clone(), "output"));
            }
        }
    }
    for (name, what) in names {
        let text = name.to_string();
        if text.chars().next().is_some_and(|c| c.is_uppercase()) {
            cx.error(
                name.span(),
                format!(
                    "{what} `{text}` must be lower case, as in `{}`: in a body an upper-case name is read as a \
                     constant of your crate",
                    crate::expand::snake_case(&text)
                ),
            );
        }
    }
}

/// The body's `let` names, known before their `let` only to say that they come too late.
fn announce_lets(scope: &mut HashMap<String, Kind>, body: &[Stmt]) {
    for stmt in body {
        if let Stmt::Let { name, .. } = stmt {
            scope.entry(name.to_string()).or_insert(Kind::LaterLet);
        }
    }
}

/// `params { b = 0 }`, `k = 1.0f32`: a nominal value is an `f64`.
fn check_nominal_values(cx: &mut Ctxt, model: &ModelDecl) {
    for p in &model.params {
        let mut e = &p.nominal;
        if let Expr::Unary(syn::ExprUnary { op: UnOp::Neg(_), expr, .. }) = e {
            e = expr;
        }
        match e {
            Expr::Lit(syn::ExprLit { lit: Lit::Int(i), .. }) => cx.error(
                i.span(),
                format!("the nominal value of `{}` is an integer; write `{}.0`", p.var.name, i.base10_digits()),
            ),
            Expr::Lit(syn::ExprLit { lit: Lit::Float(f), .. }) if !f.suffix().is_empty() && f.suffix() != "f64" => cx
                .error(
                    f.span(),
                    format!(
                        "the nominal value of `{}` is an `{}`; parameters are `f64`: write `{}`",
                        p.var.name,
                        f.suffix(),
                        f.base10_digits()
                    ),
                ),
            _ => {}
        }
    }
}

/// `observation Unicycle(..)`, `observation MState(..)`: generated type names must not collide,
/// with each other or with the structs the model generates.
fn check_type_names(cx: &mut Ctxt, model: &ModelDecl) {
    let mut seen: HashMap<String, &'static str> = HashMap::new();
    seen.insert(model.name.to_string(), "the model");
    for (suffix, what) in [
        ("State", "the model's states struct"),
        ("Input", "the model's inputs struct"),
        ("Params", "the model's parameters struct"),
        ("Noise", "the model's noise table"),
    ] {
        seen.insert(format!("{}{suffix}", model.name), what);
    }
    for o in &model.observations {
        seen.entry(format!("{}Data", o.name)).or_insert("an observation's data struct");
    }
    for f in &model.filters {
        seen.entry(format!("{}Augmented", f.name)).or_insert("a filter's augmented struct");
        seen.entry(format!("{}Init", f.name)).or_insert("a filter's initial-values struct");
    }
    for (name, what) in model
        .observations
        .iter()
        .map(|o| (&o.name, "an observation"))
        .chain(model.filters.iter().map(|f| (&f.name, "a filter")))
    {
        match seen.get(&name.to_string()) {
            Some(prev) => cx.error(name.span(), format!("duplicate name `{name}`: already used by {prev}")),
            None => {
                seen.insert(name.to_string(), what);
            }
        }
    }
}

fn lower_process(cx: &mut Ctxt, model: &ModelDecl, globals: &HashMap<String, Kind>, process: &Process) -> ProcessIr {
    let mut scope = globals.clone();
    if let Discretisation::Discrete { dt } = &process.kind {
        declare_unique(cx, &mut scope, std::iter::once(dt), Kind::SampleTime);
    }
    let block = if matches!(process.kind, Discretisation::Discrete { .. }) { "process" } else { "dynamics" };
    let mut assigned: Vec<Option<Ex>> = model.states.iter().map(|_| None).collect();
    let mut lets = Vec::new();
    let mut order = Vec::new();
    announce_lets(&mut scope, &process.body);
    for stmt in &process.body {
        match stmt {
            Stmt::Let { attrs, name, expr } => {
                let ex = lower_let(cx, &mut scope, attrs, name, expr, block);
                lets.push((name.clone(), ex));
                order.push(StmtIr::Let(lets.len() - 1));
            }
            Stmt::Assign { target, expr } => {
                let ex = lower_expr(cx, &scope, expr, block, false);
                let Some(idx) = check_process_target(cx, model, globals, target, block) else {
                    continue;
                };
                if assigned[idx].is_some() {
                    cx.error(target.name.span(), format!("state `{}` has two equations in `{block}`", target.name));
                }
                assigned[idx] = Some(ex);
                order.push(StmtIr::Assign(idx));
            }
        }
    }
    let mut equations = Vec::new();
    for (i, (state, eq)) in model.states.iter().zip(assigned).enumerate() {
        match eq {
            Some(eq) => equations.push(eq),
            // A second declaration of a name is already an error; its equation went to the first.
            None if model.states[..i].iter().any(|s| s.name == state.name) => {}
            None => {
                cx.error(state.name.span(), format!("state `{}` has no equation in `{block}`", state.name));
                equations.push(Ex::Float(syn::parse_quote!(0.0)));
            }
        }
    }
    ProcessIr { lets, equations, order }
}

/// `process(dt) { v = ...; }`: a process equation assigns a state, never an input or a parameter.
fn check_process_target(
    cx: &mut Ctxt,
    model: &ModelDecl,
    globals: &HashMap<String, Kind>,
    target: &Var,
    block: &str,
) -> Option<usize> {
    if let Some(attr) = &target.angle {
        cx.error(attr.span(), "mark the state as `#[angle]` in `states { ... }`, not in its equation");
    }
    if let Some(attr) = &target.positive {
        cx.error(
            attr.span(),
            "`#[positive]` on an equation applies to observation outputs (a range); a state is not checked, \
             and a parameter is kept positive by `params { #[positive] k = ... }`",
        );
    }
    let name = &target.name;
    match globals.get(&name.to_string()) {
        Some(Kind::State) => model.states.iter().position(|s| s.name == *name),
        Some(Kind::Input) => {
            cx.error(name.span(), format!("cannot assign to input `{name}`: inputs are known signals"));
            None
        }
        Some(Kind::Param) => {
            cx.error(
                name.span(),
                format!(
                    "cannot assign to parameter `{name}`: parameters are constant; to estimate it, list it in a `filter ... estimates {{ {name} }}`"
                ),
            );
            None
        }
        _ => {
            cx.error(
                name.span(),
                format!("`{name}` is not a state of `{}`; `{block}` assigns states only", model.name),
            );
            None
        }
    }
}

/// `let x = ...;` where `x` is already a name: `let` introduces a new name.
fn lower_let(
    cx: &mut Ctxt,
    scope: &mut HashMap<String, Kind>,
    attrs: &[syn::Attribute],
    name: &Ident,
    expr: &Expr,
    block: &str,
) -> Ex {
    if let Some(attr) = attrs.first() {
        cx.error(attr.span(), "a `let` binding takes no attributes");
    }
    let ex = lower_expr(cx, scope, expr, block, false);
    declare_unique(cx, scope, std::iter::once(name), Kind::Local);
    ex
}

fn lower_observation(cx: &mut Ctxt, globals: &HashMap<String, Kind>, obs: &ObservationDecl) -> ObservationIr {
    let block = format!("observation `{}`", obs.name);
    let mut scope = globals.clone();
    declare_unique(cx, &mut scope, obs.data.iter(), Kind::Data);
    let mut lets = Vec::new();
    let mut outputs: Vec<(Var, Ex)> = Vec::new();
    let mut order = Vec::new();
    // Outputs named like a state, parameter or datum (`x = x;` measures x): a later read of
    // the name would read the declared value, not the output, so it is refused.
    let mut shadowing: Vec<String> = Vec::new();
    announce_lets(&mut scope, &obs.body);
    for stmt in &obs.body {
        match stmt {
            Stmt::Let { attrs, name, expr } => {
                let ex = lower_let(cx, &mut scope, attrs, name, expr, &block);
                ambiguous_read(cx, &ex, &shadowing, &block);
                lets.push((name.clone(), ex));
                order.push(StmtIr::Let(lets.len() - 1));
            }
            Stmt::Assign { target, expr } => {
                let ex = lower_expr(cx, &scope, expr, &block, true);
                ambiguous_read(cx, &ex, &shadowing, &block);
                if globals.contains_key(&target.name.to_string()) || obs.data.contains(&target.name) {
                    shadowing.push(target.name.to_string());
                }
                if outputs.iter().any(|(v, _)| v.name == target.name) {
                    cx.error(target.name.span(), format!("output `{}` is assigned twice in {block}", target.name));
                    continue;
                }
                outputs.push((
                    Var {
                        docs: target.docs.clone(),
                        name: target.name.clone(),
                        angle: target.angle.clone(),
                        positive: target.positive.clone(),
                    },
                    ex,
                ));
                scope.entry(target.name.to_string()).or_insert(Kind::Output);
                order.push(StmtIr::Assign(outputs.len() - 1));
            }
        }
    }
    if outputs.is_empty() {
        cx.error(
            obs.name.span(),
            format!("observation `{}` has no outputs; assign at least one, as in `range = ...;`", obs.name),
        );
    }
    ObservationIr { lets, outputs, order }
}

/// `m_x = ...; y = m_x;` where `m_x` is also a parameter: which one the read means is ambiguous.
fn ambiguous_read(cx: &mut Ctxt, ex: &Ex, shadowing: &[String], block: &str) {
    fn walk<'a>(ex: &'a Ex, names: &[String], found: &mut Option<&'a Ident>) {
        match ex {
            Ex::Var(v) if found.is_none() && names.iter().any(|n| v == n) => *found = Some(v),
            Ex::Var(_) | Ex::Const(_) | Ex::Float(_) | Ex::Int(_) => {}
            Ex::Neg(e) | Ex::Paren(e) => walk(e, names, found),
            Ex::Binary(a, _, b) => {
                walk(a, names, found);
                walk(b, names, found);
            }
            Ex::Method { receiver, args, .. } => {
                walk(receiver, names, found);
                args.iter().for_each(|a| walk(a, names, found));
            }
        }
    }
    let mut found = None;
    walk(ex, shadowing, &mut found);
    if let Some(name) = found {
        cx.error(
            name.span(),
            format!(
                "`{name}` is both an output of {block} and a declared name; this reads the declared value, not \
                 the output: give the output a name of its own"
            ),
        );
    }
}

/// `filter F estimates { c }`: a filter estimates declared parameters, each once.
fn lower_filter(cx: &mut Ctxt, model: &ModelDecl, globals: &HashMap<String, Kind>, filter: &FilterDecl) -> FilterIr {
    let mut estimated: Vec<usize> = Vec::new();
    for name in &filter.estimates {
        match globals.get(&name.to_string()) {
            Some(Kind::Param) => {
                let idx = model.params.iter().position(|p| p.var.name == *name).expect("declared");
                if estimated.contains(&idx) {
                    cx.error(name.span(), format!("filter `{}` lists `{name}` twice", filter.name));
                } else {
                    estimated.push(idx);
                }
            }
            Some(kind) => cx.error(
                name.span(),
                format!(
                    "filter `{}` estimates `{name}`, which is {}; filters estimate parameters",
                    filter.name,
                    kind.describe()
                ),
            ),
            None => cx.error(
                name.span(),
                format!(
                    "filter `{}` estimates `{name}`, which is not a parameter of `{}`{}",
                    filter.name,
                    model.name,
                    suggest(name, globals)
                ),
            ),
        }
    }
    FilterIr { estimated }
}

/// An estimated parameter that no equation reads (neither the process nor any observation): no
/// log can tell anything about it, and its filter would carry it unchanged. Checked once the model
/// is otherwise valid, so that it is never a second error beside another.
fn check_estimates_are_read(model: &ModelDecl, process: &ProcessIr, observations: &[ObservationIr]) -> syn::Result<()> {
    fn reads(ex: &Ex, out: &mut std::collections::HashSet<String>) {
        match ex {
            Ex::Var(name) => {
                out.insert(name.to_string());
            }
            Ex::Const(_) | Ex::Float(_) | Ex::Int(_) => {}
            Ex::Neg(a) | Ex::Paren(a) => reads(a, out),
            Ex::Binary(a, _, b) => {
                reads(a, out);
                reads(b, out);
            }
            Ex::Method { receiver, args, .. } => {
                reads(receiver, out);
                args.iter().for_each(|a| reads(a, out));
            }
        }
    }
    let mut read = std::collections::HashSet::new();
    process.lets.iter().map(|l| &l.1).chain(&process.equations).for_each(|e| reads(e, &mut read));
    for o in observations {
        o.lets.iter().map(|l| &l.1).chain(o.outputs.iter().map(|o| &o.1)).for_each(|e| reads(e, &mut read));
    }
    let mut cx = Ctxt::default();
    for filter in &model.filters {
        for name in &filter.estimates {
            if !read.contains(&name.to_string()) {
                cx.error(
                    name.span(),
                    format!(
                        "filter `{}` estimates `{name}`, which no equation reads: no measurement can tell anything \
                         about it; use it in the process or an observation, or leave it out of the estimates",
                        filter.name
                    ),
                );
            }
        }
    }
    cx.finish()
}

/// Methods of the model language, by how they take their arguments.
fn method_kind(name: &str) -> Option<MethodKind> {
    Some(match name {
        "sin" | "cos" | "tan" | "asin" | "acos" | "atan" | "sinh" | "cosh" | "tanh" | "asinh" | "acosh" | "atanh"
        | "sqrt" | "cbrt" | "exp" | "exp2" | "exp_m1" | "ln" | "log2" | "log10" | "ln_1p" | "recip" => {
            MethodKind::Unary
        }
        "abs" | "signum" => MethodKind::Signed,
        "atan2" | "powd" => MethodKind::Dual(1),
        "mul_add" => MethodKind::Dual(2),
        "powi" => MethodKind::Int,
        "powf" | "log" => MethodKind::Const,
        _ => return None,
    })
}

const METHODS: &str = "sin, cos, tan, asin, acos, atan, atan2, sinh, cosh, tanh, asinh, acosh, atanh, sqrt, cbrt, exp, exp2, exp_m1, ln, log, log2, log10, ln_1p, recip, abs, signum, powi, powf, powd, mul_add";

/// A constant is a path (`std::f64::consts::PI`) or an upper-case name (`G`), evaluated as `f64`.
fn is_constant(path: &syn::Path) -> bool {
    path.segments.len() > 1 || path.get_ident().is_some_and(|i| !i.to_string().chars().any(|c| c.is_lowercase()))
}

/// Lowers one body expression, reporting every unsupported construct and unknown name in it.
fn lower_expr(cx: &mut Ctxt, scope: &HashMap<String, Kind>, expr: &Expr, block: &str, observation: bool) -> Ex {
    let lower = |cx: &mut Ctxt, e: &Expr| lower_expr(cx, scope, e, block, observation);
    match expr {
        Expr::Paren(p) => Ex::Paren(Box::new(lower(cx, &p.expr))),
        Expr::Group(g) => Ex::Paren(Box::new(lower(cx, &g.expr))),
        Expr::Lit(l) => match &l.lit {
            Lit::Float(f) if !f.suffix().is_empty() => {
                let msg = format!("`{f}`: a body computes in `f64`; write `{}` without the suffix", f.base10_digits());
                cx.error(f.span(), msg);
                Ex::Float(syn::parse_quote!(0.0))
            }
            Lit::Float(f) => Ex::Float(f.clone()),
            Lit::Int(i) => {
                let msg = format!("integer literal `{i}` in arithmetic; write `{}.0`", i.base10_digits());
                cx.error(i.span(), msg);
                Ex::Float(syn::parse_quote!(0.0))
            }
            other => {
                cx.error(other.span(), "unsupported literal in a model body; bodies compute with `f64` numbers");
                Ex::Float(syn::parse_quote!(0.0))
            }
        },
        Expr::Path(p) if p.qself.is_none() => {
            if let Some(ident) = p.path.get_ident() {
                match scope.get(&ident.to_string()) {
                    Some(Kind::Input) if observation => {
                        cx.error(
                            ident.span(),
                            format!("input `{ident}` cannot be used in {block}: observations depend on states, parameters and data"),
                        );
                        return Ex::Var(ident.clone());
                    }
                    Some(Kind::LaterLet) => {
                        cx.error(
                            ident.span(),
                            format!(
                                "`{ident}` is used before its `let`; move `let {ident} = ...;` above its first use"
                            ),
                        );
                        return Ex::Var(ident.clone());
                    }
                    Some(Kind::Output) => {
                        cx.error(
                            ident.span(),
                            format!(
                                "output `{ident}` cannot be read in {block}: outputs are what it computes; compute the \
                                 shared part once with `let` and use that in both"
                            ),
                        );
                        return Ex::Var(ident.clone());
                    }
                    Some(_) => return Ex::Var(ident.clone()),
                    None if ident == "t" || ident == "time" => {
                        cx.error(
                            ident.span(),
                            format!(
                                "the time `{ident}` is not available in {}: the model is time-invariant; give a \
                                 time-varying signal as an input",
                                block_name(block)
                            ),
                        );
                        return Ex::Var(ident.clone());
                    }
                    None if block == "dynamics" && ident == "dt" => {
                        cx.error(
                            ident.span(),
                            format!(
                                "there is no step `{ident}` in `dynamics`: its equations give dx/dt in continuous \
                                 time, and the integrator takes the step; write `process({ident}) {{ ... }}` for a \
                                 discrete-time model"
                            ),
                        );
                        return Ex::Var(ident.clone());
                    }
                    None if !is_constant(&p.path) && cx.components(&ident.to_string()).is_some() => {
                        let components = cx.components(&ident.to_string()).unwrap_or_default();
                        cx.error(
                            ident.span(),
                            format!("`{ident}` is a vector or a rotation: a body reads its components, {components}"),
                        );
                        return Ex::Var(ident.clone());
                    }
                    None if !is_constant(&p.path) => {
                        let known = if observation {
                            "a state, parameter, observation datum or `let` binding"
                        } else {
                            "a state, input, parameter or `let` binding"
                        };
                        cx.error(
                            ident.span(),
                            format!(
                                "unknown name `{ident}` in {}; it is not {known}{}",
                                block_name(block),
                                suggest(ident, scope)
                            ),
                        );
                        return Ex::Var(ident.clone());
                    }
                    None => {}
                }
            }
            Ex::Const(p.path.clone())
        }
        Expr::Unary(u) => match u.op {
            UnOp::Neg(_) => Ex::Neg(Box::new(lower(cx, &u.expr))),
            _ => unsupported(cx, expr, "only `-` is supported as a unary operator"),
        },
        Expr::Binary(b) => {
            let op = match b.op {
                BinOp::Add(_) | BinOp::Sub(_) | BinOp::Mul(_) | BinOp::Div(_) => b.op,
                BinOp::BitXor(op) => {
                    cx.error(
                        op.span,
                        "`^` is not a power (in Rust it is exclusive or); write `x.powi(2)` for an integer exponent, \
                         `x.powf(2.5)` for a constant one",
                    );
                    return Ex::Float(syn::parse_quote!(0.0));
                }
                BinOp::Rem(op) => {
                    cx.error(
                        op.span,
                        "`%` is not supported in a model body: the remainder is not smooth; declare an angle \
                         `#[angle]` to have it wrapped",
                    );
                    return Ex::Float(syn::parse_quote!(0.0));
                }
                op => {
                    cx.error_spanned(
                        &op,
                        format!(
                            "unsupported operator `{}` in a model body; use `+`, `-`, `*` and `/`",
                            quote::quote!(#op).to_string().replace(' ', "")
                        ),
                    );
                    return Ex::Float(syn::parse_quote!(0.0));
                }
            };
            Ex::Binary(Box::new(lower(cx, &b.left)), op, Box::new(lower(cx, &b.right)))
        }
        Expr::MethodCall(m) => {
            let receiver = lower(cx, &m.receiver);
            let name = m.method.to_string();
            let Some(kind) = method_kind(&name) else {
                cx.error(
                    m.method.span(),
                    format!("unsupported method `{name}`; the model language supports {METHODS}"),
                );
                return receiver;
            };
            if m.turbofish.is_some() {
                cx.error(m.method.span(), format!("`{name}` takes no type arguments"));
            }
            let expected = match kind {
                MethodKind::Unary | MethodKind::Signed => 0,
                MethodKind::Dual(n) => n,
                MethodKind::Int | MethodKind::Const => 1,
            };
            if m.args.len() != expected {
                cx.error(
                    m.method.span(),
                    format!(
                        "`{name}` takes {expected} argument{}, found {}",
                        if expected == 1 { "" } else { "s" },
                        m.args.len()
                    ),
                );
                return receiver;
            }
            let args = m
                .args
                .iter()
                .map(|a| match kind {
                    MethodKind::Int => match a {
                        Expr::Lit(syn::ExprLit { lit: Lit::Int(i), .. }) => Ex::Int(i.clone()),
                        Expr::Unary(syn::ExprUnary { op: UnOp::Neg(_), expr, .. })
                            if matches!(expr.as_ref(), Expr::Lit(syn::ExprLit { lit: Lit::Int(_), .. })) =>
                        {
                            let n = quote::quote!(#expr).to_string();
                            let x = &m.receiver;
                            let x = quote::quote!(#x).to_string();
                            let fix = if n == "1" { format!("{x}.recip()") } else { format!("{x}.powi({n}).recip()") };
                            cx.error(a.span(), format!("`powi` takes no negative exponent; write `{fix}`"));
                            Ex::Float(syn::parse_quote!(0.0))
                        }
                        _ => {
                            cx.error(a.span(), "the exponent of `powi` must be an integer literal, as in `x.powi(2)`");
                            Ex::Float(syn::parse_quote!(0.0))
                        }
                    },
                    MethodKind::Const => match a {
                        Expr::Lit(syn::ExprLit { lit: Lit::Float(f), .. }) => Ex::Float(f.clone()),
                        Expr::Path(p) if is_constant(&p.path) && !p.path.get_ident().is_some_and(|i| scope.contains_key(&i.to_string())) => {
                            Ex::Const(p.path.clone())
                        }
                        _ => {
                            cx.error(
                                a.span(),
                                format!("the argument of `{name}` must be a constant `f64`, as in `x.{name}(2.5)`; for a variable exponent use `x.powd(y)`"),
                            );
                            Ex::Float(syn::parse_quote!(0.0))
                        }
                    },
                    _ => lower(cx, a),
                })
                .collect();
            Ex::Method { receiver: Box::new(receiver), method: m.method.clone(), kind, args }
        }
        Expr::Call(c) => unsupported(
            cx,
            &c.func,
            "function calls are not supported in a model body; use method syntax, as in `x.sin()` or `y.atan2(x)`",
        ),
        Expr::If(i) => unsupported_at(
            cx,
            i.if_token.span,
            "`if` is not supported in a model body: the equations must be smooth for the Jacobians",
        ),
        Expr::Match(m) => unsupported_at(
            cx,
            m.match_token.span,
            "`match` is not supported in a model body: the equations must be smooth for the Jacobians",
        ),
        Expr::Closure(c) => unsupported_at(cx, c.or1_token.span, "closures are not supported in a model body"),
        Expr::Field(f) => {
            let member = &f.member;
            let member = quote::quote!(#member).to_string();
            let msg = if method_kind(&member).is_some() {
                let base = &f.base;
                format!("`{member}` is a method: call it with parentheses, `{}.{member}()`", quote::quote!(#base))
            } else if let Some(components) = field_base(&f.base).and_then(|b| cx.components(&b).map(|c| (b, c))) {
                let (base, components) = components;
                format!(
                    "a vector's or a rotation's components are names of their own: write `{base}_{member}` ({components})"
                )
            } else {
                format!(
                    "field access is not supported in a model body; declare `{member}` as a state, input, parameter or observation data"
                )
            };
            unsupported(cx, expr, &msg)
        }
        Expr::Cast(c) => {
            unsupported_at(cx, c.as_token.span, "no cast is needed: every number in a body is already an `f64`")
        }
        Expr::Tuple(_) | Expr::Array(_) | Expr::Index(_) => unsupported(
            cx,
            expr,
            "tuples and arrays are not supported in a model body: declare one named state, input, parameter or \
             output per component",
        ),
        Expr::Macro(m) => unsupported(cx, &m.mac.path, "macros are not supported in a model body"),
        Expr::Assign(a) => {
            unsupported_at(cx, a.eq_token.span, "an equation is `name = expression;`, one per statement")
        }
        _ => unsupported(
            cx,
            expr,
            "unsupported syntax in a model body; bodies are arithmetic (`+ - * /`), method calls, literals and names",
        ),
    }
}

fn block_name(block: &str) -> String {
    if block.starts_with("observation") { block.to_string() } else { format!("`{block}`") }
}

fn unsupported(cx: &mut Ctxt, tokens: &dyn quote::ToTokens, msg: &str) -> Ex {
    cx.error_spanned(tokens, msg);
    Ex::Float(syn::parse_quote!(0.0))
}

fn unsupported_at(cx: &mut Ctxt, span: proc_macro2::Span, msg: &str) -> Ex {
    cx.error(span, msg);
    Ex::Float(syn::parse_quote!(0.0))
}

/// The name a field access `q.x` starts from, if it is a plain name.
fn field_base(base: &Expr) -> Option<String> {
    match base {
        Expr::Path(p) => p.path.get_ident().map(|i| i.to_string()),
        _ => None,
    }
}

/// "; did you mean `phi`?" for a name one or two edits away from a known one.
fn suggest(name: &Ident, scope: &HashMap<String, Kind>) -> String {
    let name = name.to_string();
    let best = scope
        .keys()
        .map(|k| (edit_distance(&name, k), k))
        .filter(|(d, k)| *d <= 2 && *d < k.len())
        .min_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(b.1)));
    match best {
        Some((_, k)) => format!("; did you mean `{k}`?"),
        None => String::new(),
    }
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for j in 0..b.len() {
            let cur = row[j + 1];
            row[j + 1] = if ca == b[j] { prev } else { 1 + prev.min(row[j]).min(row[j + 1]) };
            prev = cur;
        }
    }
    row[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Levenshtein distances by hand: substitutions, insertions and deletions at either end.
    #[test]
    fn edit_distance_counts_single_character_edits() {
        for (a, b, d) in [
            ("kitten", "sitting", 3),
            ("", "abc", 3),
            ("abc", "", 3),
            ("ab", "ba", 2),
            ("phi", "phi", 0),
            ("omega", "omgea", 2),
            ("x", "xa", 1),
        ] {
            assert_eq!(edit_distance(a, b), d, "{a} -> {b}");
        }
    }
}
