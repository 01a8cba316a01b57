//! Parsing: tokens to the syntax tree in `ast`. Syntax only; meaning is checked in `check`.
//! Section keywords (`states`, `process`, ...) are plain identifiers, not Rust keywords.

use crate::ast::*;
use syn::parse::{Parse, ParseStream};
use syn::punctuated::Punctuated;
use syn::{Attribute, Expr, Ident, Token, Visibility, braced, parenthesized};

const SECTIONS: &str = "`states`, `inputs`, `params`, `process`, `dynamics`, `observation` or `filter`";

impl Parse for ModelDecl {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        let mut attrs = input.call(Attribute::parse_outer)?;
        let jacobians = jacobians_attr(&mut attrs)?;
        let docs = docs_only(attrs)?;
        let vis: Visibility = input.parse()?;
        let kw: Ident = input.parse()?;
        if kw != "model" {
            return Err(syn::Error::new(kw.span(), format!("expected `model`, found `{kw}`")));
        }
        let name: Ident = input.parse()?;
        let content;
        braced!(content in input);
        let mut model = ModelDecl {
            docs,
            vis,
            name,
            jacobians,
            states: Vec::new(),
            vectors: Vec::new(),
            inputs: Vec::new(),
            params: Vec::new(),
            process: None,
            observations: Vec::new(),
            filters: Vec::new(),
        };
        let mut seen: Vec<String> = Vec::new();
        // Vector declarations and rotations, so that `estimates { b }` can name b_x, b_y, b_z.
        let mut groups: Vec<VectorGroup> = Vec::new();
        while !content.is_empty() {
            let attrs = content.call(Attribute::parse_outer)?;
            let kw: Ident = content.parse()?;
            let section = kw.to_string();
            let once = matches!(section.as_str(), "states" | "inputs" | "params" | "process" | "dynamics");
            if once && seen.contains(&section) {
                return Err(syn::Error::new(kw.span(), format!("duplicate section `{section}`")));
            }
            if (section == "process" && seen.iter().any(|s| s == "dynamics"))
                || (section == "dynamics" && seen.iter().any(|s| s == "process"))
            {
                return Err(syn::Error::new(
                    kw.span(),
                    "a model has one process model: either `process(dt)` (discrete time) or `dynamics(...)` (continuous time)",
                ));
            }
            seen.push(section.clone());
            match section.as_str() {
                "states" => {
                    no_attrs(&attrs, &kw)?;
                    model.states = parse_vars(&content, true, &mut groups)?;
                }
                "inputs" => {
                    no_attrs(&attrs, &kw)?;
                    model.inputs = parse_vars(&content, false, &mut groups)?;
                }
                "params" => {
                    no_attrs(&attrs, &kw)?;
                    model.params = parse_params(&content, &mut groups)?;
                }
                "process" => {
                    no_attrs(&attrs, &kw)?;
                    let args;
                    let parens = parenthesized!(args in content);
                    if args.is_empty() {
                        return Err(syn::Error::new(
                            parens.span.join(),
                            "`process` needs the name of its sample time: `process(dt)`",
                        ));
                    }
                    let dt: Ident = args.parse()?;
                    if !args.is_empty() {
                        return Err(args.error("`process` takes one name, the sample time: `process(dt)`"));
                    }
                    let body = parse_body(&content)?;
                    model.process = Some(Process { kind: Discretisation::Discrete { dt }, body });
                }
                "dynamics" => {
                    no_attrs(&attrs, &kw)?;
                    let args;
                    parenthesized!(args in content);
                    let method: Ident = args.parse()?;
                    let kind = match method.to_string().as_str() {
                        "euler" => Discretisation::Euler,
                        "rk4" => Discretisation::Rk4,
                        other => {
                            return Err(syn::Error::new(
                                method.span(),
                                format!("unknown integrator `{other}`; expected `euler` or `rk4`"),
                            ));
                        }
                    };
                    if !args.is_empty() {
                        return Err(args.error("`dynamics` takes one integrator: `dynamics(euler)` or `dynamics(rk4)`"));
                    }
                    let body = parse_body(&content)?;
                    model.process = Some(Process { kind, body });
                }
                "observation" => {
                    let docs = docs_only(attrs)?;
                    let name: Ident = content.parse()?;
                    let args;
                    parenthesized!(args in content);
                    // A datum is a name or a vector `c[3]`, which declares c_x, c_y, c_z (in that order).
                    let mut data = Vec::new();
                    while !args.is_empty() {
                        let (name, vector) = parse_declared_names(&args, &mut groups, false)?;
                        data.extend(vector.unwrap_or_else(|| vec![name]));
                        if args.is_empty() {
                            break;
                        }
                        args.parse::<Token![,]>()?;
                    }
                    let body = parse_body(&content)?;
                    model.observations.push(ObservationDecl { docs, name, data, body });
                }
                "filter" => {
                    let docs = docs_only(attrs)?;
                    let name: Ident = content.parse()?;
                    let expected =
                        format!("write `filter {name} estimates {{ ... }}`, listing the parameters it estimates");
                    if !content.peek(Ident) {
                        return Err(content.error(format!("expected `estimates`: {expected}")));
                    }
                    let kw: Ident = content.parse()?;
                    if kw != "estimates" {
                        return Err(syn::Error::new(
                            kw.span(),
                            format!("expected `estimates`, found `{kw}`: {expected}"),
                        ));
                    }
                    let list;
                    braced!(list in content);
                    let estimates = Punctuated::<Ident, Token![,]>::parse_terminated(&list)?.into_iter().collect();
                    model.filters.push(FilterDecl { docs, name, estimates });
                }
                other => {
                    return Err(syn::Error::new(kw.span(), format!("unknown section `{other}`; expected {SECTIONS}")));
                }
            }
        }
        // `estimates { b }` of a vector parameter b[3] estimates its three components.
        for filter in &mut model.filters {
            let mut estimates = Vec::new();
            for e in std::mem::take(&mut filter.estimates) {
                match groups.iter().find(|g| g.name == e) {
                    Some(g) if g.param => {
                        estimates.extend(g.components.iter().map(|c| Ident::new(&c.to_string(), e.span())))
                    }
                    Some(g) => {
                        let components = g.components.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(", ");
                        let what = if g.rotation {
                            "a rotation state, which every filter estimates anyway"
                        } else {
                            "a vector of states or inputs"
                        };
                        return Err(syn::Error::new(
                            e.span(),
                            format!(
                                "filter `{}` estimates `{e}`, {what} ({components}); filters estimate parameters",
                                filter.name
                            ),
                        ));
                    }
                    None => estimates.push(e),
                }
            }
            filter.estimates = estimates;
        }
        model.vectors = groups;
        Ok(model)
    }
}

/// `#[jacobians(symbolic)]` (the default: derivatives taken at compile time),
/// `#[jacobians(unrolled)]` (symbolic, a continuous model's RK4 step as one expression) or
/// `#[jacobians(autodiff)]` (dual numbers at run time), taken out of the model's attributes.
fn jacobians_attr(attrs: &mut Vec<Attribute>) -> syn::Result<Jacobians> {
    let mut jacobians = Jacobians::Symbolic;
    let mut found = false;
    for attr in attrs.extract_if(.., |a| a.path().is_ident("jacobians")) {
        if std::mem::replace(&mut found, true) {
            return Err(syn::Error::new_spanned(attr, "`#[jacobians(...)]` is given twice"));
        }
        let how: Ident = attr.parse_args().map_err(|e| {
            syn::Error::new(
                e.span(),
                "expected `#[jacobians(symbolic)]`, `#[jacobians(unrolled)]` or `#[jacobians(autodiff)]`",
            )
        })?;
        jacobians = match how.to_string().as_str() {
            "symbolic" => Jacobians::Symbolic,
            "unrolled" => Jacobians::Unrolled,
            "autodiff" => Jacobians::Autodiff,
            other => {
                return Err(syn::Error::new(
                    how.span(),
                    format!(
                        "unknown Jacobians `{other}`; expected `symbolic` (compile time), `unrolled` (compile time, one expression per step) or `autodiff` (dual numbers)"
                    ),
                ));
            }
        };
    }
    Ok(jacobians)
}

/// Splits attributes into docs and `#[angle]`; anything else is an error at the attribute.
fn split_attrs(attrs: Vec<Attribute>) -> syn::Result<(Vec<Attribute>, Option<Attribute>)> {
    let mut docs = Vec::new();
    let mut angle = None;
    for attr in attrs {
        if attr.path().is_ident("doc") {
            docs.push(attr);
        } else if attr.path().is_ident("angle") {
            attr.meta.require_path_only()?;
            angle = Some(attr);
        } else if attr.path().is_ident("rotation") {
            return Err(syn::Error::new_spanned(
                attr.path(),
                "`#[rotation]` applies to states only: `states { #[rotation] q }` declares the unit quaternion \
                 q_w, q_x, q_y, q_z",
            ));
        } else if attr.path().is_ident("positive") || attr.path().is_ident("bounded") {
            return Err(syn::Error::new_spanned(
                attr.path(),
                "`#[positive]` and `#[bounded(lo, hi)]` apply to parameters, where a filter keeps an estimated \
                 parameter inside its domain; `#[positive]` also to an observation output (`#[positive] range = ...;`), \
                 whose measurements must be positive",
            ));
        } else {
            return Err(syn::Error::new_spanned(
                attr.path(),
                format!(
                    "unknown attribute `#[{}]`; the model language knows `#[angle]`, `#[rotation]` (on states), `#[positive]` (on parameters and observation outputs), `#[bounded(lo, hi)]` (on parameters) and doc comments",
                    quote::ToTokens::to_token_stream(attr.path()).to_string().replace(' ', "")
                ),
            ));
        }
    }
    Ok((docs, angle))
}

fn docs_only(attrs: Vec<Attribute>) -> syn::Result<Vec<Attribute>> {
    let (docs, angle) = split_attrs(attrs)?;
    if let Some(attr) = angle {
        return Err(syn::Error::new_spanned(attr, "`#[angle]` applies to states, parameters and observation outputs"));
    }
    Ok(docs)
}

fn no_attrs(attrs: &[Attribute], kw: &Ident) -> syn::Result<()> {
    match attrs.first() {
        Some(attr) => Err(syn::Error::new_spanned(attr, format!("section `{kw}` takes no attributes"))),
        None => Ok(()),
    }
}

/// The components a vector declaration `b[3]` stands for.
const AXES: [&str; 3] = ["x", "y", "z"];

/// `name` or `name[3]` after a declaration's attributes: the names it declares, `b_x, b_y, b_z`
/// for a vector (spanned at `b`, so that every mistake with a component points at the declaration).
fn parse_declared_names(
    input: ParseStream,
    groups: &mut Vec<VectorGroup>,
    param: bool,
) -> syn::Result<(Ident, Option<Vec<Ident>>)> {
    let name: Ident = input.parse()?;
    if !input.peek(syn::token::Bracket) {
        return Ok((name, None));
    }
    let components = vector_components(input, &name)?;
    groups.push(VectorGroup { name: name.clone(), components: components.clone(), param, rotation: false });
    Ok((name, Some(components)))
}

/// `[3]` after `name`: name_x, name_y, name_z.
fn vector_components(input: ParseStream, name: &Ident) -> syn::Result<Vec<Ident>> {
    let inner;
    let brackets = syn::bracketed!(inner in input);
    let wrong = || {
        syn::Error::new(
            brackets.span.join(),
            format!("a vector declaration has three components: `{name}[3]` declares {name}_x, {name}_y, {name}_z"),
        )
    };
    let len: syn::LitInt = inner.parse().map_err(|_| wrong())?;
    if len.base10_parse::<usize>().ok() != Some(3) || !inner.is_empty() {
        return Err(wrong());
    }
    Ok(AXES.iter().map(|a| Ident::new(&format!("{name}_{a}"), name.span())).collect())
}

/// One entry of a `states` or `inputs` list: a name, a vector `b[3]`, or (states only) a
/// rotation `#[rotation] q`, which declares q_w, q_x, q_y, q_z.
fn parse_var(input: ParseStream, allow_rotation: bool, groups: &mut Vec<VectorGroup>) -> syn::Result<Vec<Var>> {
    let mut attrs = input.call(Attribute::parse_outer)?;
    let rotation: Vec<Attribute> = attrs.extract_if(.., |a| allow_rotation && a.path().is_ident("rotation")).collect();
    let (docs, angle) = split_attrs(attrs)?;
    let (name, vector) = parse_declared_names(input, groups, false)?;
    if let Some(attr) = rotation.first() {
        if attr.meta.require_path_only().is_err() {
            return Err(syn::Error::new_spanned(
                &attr.meta,
                "`#[rotation]` takes no arguments: it declares a Hamilton unit quaternion [w, x, y, z], body to world",
            ));
        }
        if let Some(angle) = &angle {
            return Err(syn::Error::new_spanned(
                angle,
                "a `#[rotation]` is not an `#[angle]`: its error is kept as a rotation vector, never wrapped",
            ));
        }
        if vector.is_some() {
            return Err(syn::Error::new(
                name.span(),
                format!("a `#[rotation]` is a unit quaternion, not a vector: write `#[rotation] {name}`"),
            ));
        }
        let components: Vec<Var> = ["w", "x", "y", "z"]
            .iter()
            .map(|a| Var {
                docs: docs.clone(),
                name: Ident::new(&format!("{name}_{a}"), name.span()),
                angle: None,
                positive: None,
            })
            .collect();
        groups.push(VectorGroup {
            name: name.clone(),
            components: components.iter().map(|v| v.name.clone()).collect(),
            param: false,
            rotation: true,
        });
        return Ok(components);
    }
    let names = vector.unwrap_or_else(|| vec![name]);
    Ok(names.into_iter().map(|name| Var { docs: docs.clone(), name, angle: angle.clone(), positive: None }).collect())
}

fn parse_vars(input: ParseStream, allow_rotation: bool, groups: &mut Vec<VectorGroup>) -> syn::Result<Vec<Var>> {
    let content;
    braced!(content in input);
    let mut vars = Vec::new();
    while !content.is_empty() {
        vars.extend(parse_var(&content, allow_rotation, groups)?);
        if content.is_empty() {
            break;
        }
        content.parse::<Token![,]>()?;
    }
    Ok(vars)
}

fn parse_params(input: ParseStream, groups: &mut Vec<VectorGroup>) -> syn::Result<Vec<Param>> {
    let content;
    braced!(content in input);
    let mut params = Vec::new();
    while !content.is_empty() {
        let (domain, attrs) = parse_domain(content.call(Attribute::parse_outer)?)?;
        let (docs, angle) = split_attrs(attrs)?;
        let (name, vector) = parse_declared_names(&content, groups, true)?;
        if !content.peek(Token![=]) {
            let example = if vector.is_some() { "[0.0, 0.0, 0.0]" } else { "0.0" };
            return Err(syn::Error::new(
                name.span(),
                format!("parameter `{name}` needs a nominal value: `{name} = {example}`"),
            ));
        }
        content.parse::<Token![=]>()?;
        let nominal: Expr = content.parse()?;
        match vector {
            None => params.push(Param { var: Var { docs, name, angle, positive: None }, nominal, domain }),
            Some(components) => {
                // `g[3] = [0.0, 0.0, 9.81]`, or one value for all three.
                let nominals: Vec<Expr> = match &nominal {
                    Expr::Array(a) if a.elems.len() == 3 => a.elems.iter().cloned().collect(),
                    Expr::Array(a) => {
                        return Err(syn::Error::new_spanned(
                            a,
                            format!("`{name}[3]` needs three nominal values, `[x, y, z]`, or one for all three"),
                        ));
                    }
                    e => vec![e.clone(); 3],
                };
                for (c, nominal) in components.into_iter().zip(nominals) {
                    params.push(Param {
                        var: Var { docs: docs.clone(), name: c, angle: angle.clone(), positive: None },
                        nominal,
                        domain,
                    });
                }
            }
        }
        if content.is_empty() {
            break;
        }
        content.parse::<Token![,]>()?;
    }
    Ok(params)
}

fn parse_body(input: ParseStream) -> syn::Result<Vec<Stmt>> {
    let content;
    braced!(content in input);
    let mut stmts = Vec::new();
    while !content.is_empty() {
        let attrs = content.call(Attribute::parse_outer)?;
        if content.peek(Token![let]) {
            content.parse::<Token![let]>()?;
            if let Some(m) = content.parse::<Option<Token![mut]>>()? {
                return Err(syn::Error::new(
                    m.span,
                    "`let mut` is not needed: a `let` binding is computed once, as `let w = ...;`",
                ));
            }
            let name: Ident = content.parse()?;
            content.parse::<Token![=]>()?;
            let expr: Expr = content.parse()?;
            end_of_statement(&content, &expr)?;
            stmts.push(Stmt::Let { attrs, name, expr: Box::new(expr) });
        } else {
            // `#[positive]` on an assignment marks an observation output (checked in `check`).
            let (positive, attrs): (Vec<Attribute>, Vec<Attribute>) =
                attrs.into_iter().partition(|a| a.path().is_ident("positive"));
            let positive = match positive.into_iter().next() {
                Some(attr) => {
                    attr.meta.require_path_only()?;
                    Some(attr)
                }
                None => None,
            };
            let (docs, angle) = split_attrs(attrs)?;
            let name: Ident = content.parse()?;
            if content.peek(syn::token::Bracket) {
                // `f[3] = [fx, fy, fz];`: three equations, f_x, f_y, f_z. Anything else in brackets
                // (`f[0] = ...`) is `component_target`'s error.
                let fork = content.fork();
                if !(vector_components(&fork, &name).is_ok() && fork.peek(Token![=])) {
                    component_target(&content, &name)?;
                }
                let components = vector_components(&content, &name)?;
                content.parse::<Token![=]>()?;
                let expr: Expr = content.parse()?;
                end_of_statement(&content, &expr)?;
                let Expr::Array(array) = &expr else {
                    return Err(syn::Error::new_spanned(
                        &expr,
                        format!("`{name}[3]` takes three equations as `[x, y, z]`"),
                    ));
                };
                if array.elems.len() != 3 {
                    return Err(syn::Error::new_spanned(
                        array,
                        format!("`{name}[3]` takes three equations, `[x, y, z]`, one per component"),
                    ));
                }
                for (c, e) in components.into_iter().zip(array.elems.iter()) {
                    let target = Var { docs: docs.clone(), name: c, angle: angle.clone(), positive: positive.clone() };
                    stmts.push(Stmt::Assign { target, expr: Box::new(e.clone()) });
                }
                continue;
            }
            component_target(&content, &name)?;
            compound_assignment(&content, &name)?;
            content.parse::<Token![=]>()?;
            let expr: Expr = content.parse()?;
            end_of_statement(&content, &expr)?;
            stmts.push(Stmt::Assign { target: Var { docs, name, angle, positive }, expr: Box::new(expr) });
        }
    }
    Ok(stmts)
}

/// `x = a + b` with no `;`: reported at the end of the expression, not at the next statement.
fn end_of_statement(input: ParseStream, expr: &Expr) -> syn::Result<()> {
    if input.peek(Token![;]) {
        input.parse::<Token![;]>()?;
        return Ok(());
    }
    let last = quote::ToTokens::into_token_stream(expr).into_iter().last();
    let span = last.map_or_else(|| input.span(), |t| t.span());
    Err(syn::Error::new(span, "expected `;` after this equation"))
}

/// `q.w = ...` or `f[0] = ...`: a component of a vector or a rotation is a name of its own, and
/// an output is a scalar.
fn component_target(input: ParseStream, name: &Ident) -> syn::Result<()> {
    if input.peek(Token![.]) {
        let fork = input.fork();
        fork.parse::<Token![.]>()?;
        let member = fork.parse::<Ident>().map(|m| m.to_string()).unwrap_or_else(|_| "x".into());
        return Err(input.error(format!(
            "a component of a vector or a rotation is a name of its own: write `{name}_{member} = ...;`"
        )));
    }
    if input.peek(syn::token::Bracket) {
        return Err(input.error(format!(
            "an equation assigns one scalar, `{name}_x = ...;`, or a vector's three, `{name}[3] = [x, y, z];`"
        )));
    }
    Ok(())
}

/// `x += 1.0`: the language has equations, not updates.
fn compound_assignment(input: ParseStream, name: &Ident) -> syn::Result<()> {
    let op = if input.peek(Token![+=]) {
        "+"
    } else if input.peek(Token![-=]) {
        "-"
    } else if input.peek(Token![*=]) {
        "*"
    } else if input.peek(Token![/=]) {
        "/"
    } else {
        return Ok(());
    };
    Err(input.error(format!(
        "`{op}=` is not an equation: write `{name} = {name} {op} ...;`, each state's next value (or derivative) in full"
    )))
}

/// `#[positive]` or `#[bounded(lo, hi)]` on a parameter, split from its other attributes.
fn parse_domain(attrs: Vec<Attribute>) -> syn::Result<(Option<crate::ast::Domain>, Vec<Attribute>)> {
    use crate::ast::Domain;
    let mut domain: Option<(Domain, Attribute)> = None;
    let mut rest = Vec::new();
    for attr in attrs {
        let this = if attr.path().is_ident("positive") {
            attr.meta.require_path_only()?;
            Domain::Positive
        } else if attr.path().is_ident("bounded") {
            let bounds = attr.parse_args_with(Punctuated::<Expr, Token![,]>::parse_terminated)?;
            let number = |e: &Expr| -> Option<f64> {
                let (negative, e) = match e {
                    Expr::Unary(syn::ExprUnary { op: syn::UnOp::Neg(_), expr, .. }) => (true, expr.as_ref()),
                    e => (false, e),
                };
                match e {
                    Expr::Lit(syn::ExprLit { lit: syn::Lit::Float(f), .. }) => f.base10_parse::<f64>().ok(),
                    _ => None,
                }
                .map(|v| if negative { -v } else { v })
            };
            let values: Vec<Option<f64>> = bounds.iter().map(number).collect();
            if values.len() != 2 {
                return Err(syn::Error::new_spanned(
                    &attr.meta,
                    "`#[bounded]` takes two bounds: `#[bounded(0.0, 1.0)]`",
                ));
            }
            for (e, v) in bounds.iter().zip(&values) {
                if v.is_none() {
                    return Err(syn::Error::new_spanned(
                        e,
                        "a bound of `#[bounded]` must be a number literal, as in `#[bounded(0.0, 1.0)]`",
                    ));
                }
            }
            let (lo, hi) = (values[0].unwrap_or_default(), values[1].unwrap_or_default());
            if lo >= hi || lo.is_nan() || hi.is_nan() {
                return Err(syn::Error::new_spanned(
                    &attr.meta,
                    format!("the lower bound {lo} of `#[bounded]` must be below the upper bound {hi}"),
                ));
            }
            Domain::Bounded(lo, hi)
        } else {
            rest.push(attr);
            continue;
        };
        if let Some((_, first)) = &domain {
            return Err(syn::Error::new_spanned(
                attr.path(),
                format!(
                    "a parameter has one domain; `#[{}]` is already given",
                    quote::ToTokens::to_token_stream(first.path())
                ),
            ));
        }
        domain = Some((this, attr));
    }
    Ok((domain.map(|d| d.0), rest))
}
