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
            inputs: Vec::new(),
            params: Vec::new(),
            process: None,
            observations: Vec::new(),
            filters: Vec::new(),
        };
        let mut seen: Vec<String> = Vec::new();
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
                    model.states = parse_vars(&content)?;
                }
                "inputs" => {
                    no_attrs(&attrs, &kw)?;
                    model.inputs = parse_vars(&content)?;
                }
                "params" => {
                    no_attrs(&attrs, &kw)?;
                    model.params = parse_params(&content)?;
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
                    let data = Punctuated::<Ident, Token![,]>::parse_terminated(&args)?.into_iter().collect();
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
        } else if attr.path().is_ident("positive") || attr.path().is_ident("bounded") {
            return Err(syn::Error::new_spanned(
                attr.path(),
                "`#[positive]` and `#[bounded(lo, hi)]` apply to parameters only: a filter keeps an estimated \
                 parameter inside its domain",
            ));
        } else {
            return Err(syn::Error::new_spanned(
                attr.path(),
                format!(
                    "unknown attribute `#[{}]`; the model language knows `#[angle]`, `#[positive]` and `#[bounded(lo, hi)]` (on parameters) and doc comments",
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

fn parse_var(input: ParseStream) -> syn::Result<Var> {
    let (docs, angle) = split_attrs(input.call(Attribute::parse_outer)?)?;
    let name: Ident = input.parse()?;
    Ok(Var { docs, name, angle })
}

fn parse_vars(input: ParseStream) -> syn::Result<Vec<Var>> {
    let content;
    braced!(content in input);
    Ok(Punctuated::<Var, Token![,]>::parse_terminated_with(&content, parse_var)?.into_iter().collect())
}

fn parse_params(input: ParseStream) -> syn::Result<Vec<Param>> {
    let content;
    braced!(content in input);
    let parse_param = |input: ParseStream| -> syn::Result<Param> {
        let (domain, attrs) = parse_domain(input.call(Attribute::parse_outer)?)?;
        let (docs, angle) = split_attrs(attrs)?;
        let var = Var { docs, name: input.parse()?, angle };
        if !input.peek(Token![=]) {
            return Err(syn::Error::new(
                var.name.span(),
                format!("parameter `{}` needs a nominal value: `{} = 0.0`", var.name, var.name),
            ));
        }
        input.parse::<Token![=]>()?;
        let nominal: Expr = input.parse()?;
        Ok(Param { var, nominal, domain })
    };
    Ok(Punctuated::<Param, Token![,]>::parse_terminated_with(&content, parse_param)?.into_iter().collect())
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
            let (docs, angle) = split_attrs(attrs)?;
            let name: Ident = content.parse()?;
            compound_assignment(&content, &name)?;
            content.parse::<Token![=]>()?;
            let expr: Expr = content.parse()?;
            end_of_statement(&content, &expr)?;
            stmts.push(Stmt::Assign { target: Var { docs, name, angle }, expr: Box::new(expr) });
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
