//! `check` on the workspace's own models: each is accepted, and its lowered bodies compute what
//! the source says. The source is evaluated here directly from `syn`'s tree, the lowered
//! expressions through the IR, both in `f64` at random points, statement by statement in the
//! order the IR records.

use crate::ast::{Discretisation, Stmt};
use crate::ir::{Ex, StmtIr};
use crate::test_support::{apply, workspace_models};
use quote::ToTokens;
use std::collections::HashMap;
use syn::{BinOp, Expr, Lit, UnOp};

type Env = HashMap<String, f64>;

fn binary(op: &BinOp, a: f64, b: f64) -> f64 {
    match op {
        BinOp::Add(_) => a + b,
        BinOp::Sub(_) => a - b,
        BinOp::Mul(_) => a * b,
        BinOp::Div(_) => a / b,
        _ => panic!("not in the language"),
    }
}

/// A named constant's value: any fixed number per path, the same on both sides.
fn constant(path: &syn::Path, consts: &mut Env, next: &mut impl FnMut() -> f64) -> f64 {
    let key = path.to_token_stream().to_string();
    *consts.entry(key).or_insert_with(next)
}

/// The source, directly.
fn source(e: &Expr, env: &Env, consts: &mut Env, next: &mut impl FnMut() -> f64) -> f64 {
    let mut s = |e: &Expr| source(e, env, consts, next);
    match e {
        Expr::Paren(p) => s(&p.expr),
        Expr::Group(g) => s(&g.expr),
        Expr::Lit(l) => match &l.lit {
            Lit::Float(f) => f.base10_parse().expect("a float"),
            Lit::Int(i) => i.base10_parse().expect("an integer"),
            _ => panic!("not in the language"),
        },
        Expr::Unary(u) if matches!(u.op, UnOp::Neg(_)) => -s(&u.expr),
        Expr::Binary(b) => {
            let (l, r) = (s(&b.left), s(&b.right));
            binary(&b.op, l, r)
        }
        Expr::MethodCall(m) => {
            let mut args = vec![s(&m.receiver)];
            args.extend(m.args.iter().map(&mut s));
            apply(&m.method.to_string(), &args)
        }
        Expr::Path(p) => match p.path.get_ident().and_then(|i| env.get(&i.to_string())) {
            Some(v) => *v,
            None => constant(&p.path, consts, next),
        },
        other => panic!("not in the language: {}", other.to_token_stream()),
    }
}

/// The lowered expression.
fn lowered(e: &Ex, env: &Env, consts: &mut Env, next: &mut impl FnMut() -> f64) -> f64 {
    let mut l = |e: &Ex| lowered(e, env, consts, next);
    match e {
        Ex::Var(v) => env[&v.to_string()],
        Ex::Const(p) => constant(p, consts, next),
        Ex::Float(f) => f.base10_parse().expect("a float"),
        Ex::Int(i) => i.base10_parse().expect("an integer"),
        Ex::Neg(a) => -l(a),
        Ex::Paren(a) => l(a),
        Ex::Binary(a, op, b) => {
            let (a, b) = (l(a), l(b));
            binary(op, a, b)
        }
        Ex::Method { receiver, method, args, .. } => {
            let mut values = vec![l(receiver)];
            values.extend(args.iter().map(&mut l));
            apply(&method.to_string(), &values)
        }
    }
}

/// The statements' results by assigned name, from the source.
fn run_source(body: &[Stmt], mut env: Env, consts: &mut Env, next: &mut impl FnMut() -> f64) -> Env {
    let mut out = Env::new();
    for stmt in body {
        match stmt {
            Stmt::Let { name, expr, .. } => {
                let v = source(expr, &env, consts, next);
                env.insert(name.to_string(), v);
            }
            Stmt::Assign { target, expr } => {
                out.insert(target.name.to_string(), source(expr, &env, consts, next));
            }
        }
    }
    out
}

/// The same from the IR, in its recorded order; `assigned(i)` names the target of `Assign(i)`.
fn run_lowered(
    lets: &[(syn::Ident, Ex)],
    assigns: &[(String, &Ex)],
    order: &[StmtIr],
    mut env: Env,
    consts: &mut Env,
    next: &mut impl FnMut() -> f64,
) -> Env {
    let mut out = Env::new();
    for stmt in order {
        match stmt {
            StmtIr::Let(i) => {
                let v = lowered(&lets[*i].1, &env, consts, next);
                env.insert(lets[*i].0.to_string(), v);
            }
            StmtIr::Assign(i) => {
                out.insert(assigns[*i].0.clone(), lowered(assigns[*i].1, &env, consts, next));
            }
        }
    }
    out
}

/// The same through the symbolic graph: every name a variable slot, every let a node, each
/// expression lowered by `Graph::lower` and evaluated as the emitted code would compute it.
fn run_graph(lets: &[(syn::Ident, Ex)], assigns: &[(String, &Ex)], order: &[StmtIr], env: &Env, consts: &Env) -> Env {
    let mut g = crate::symbolic::Graph::new();
    let names: Vec<&String> = env.keys().collect();
    let values: Vec<f64> = names.iter().map(|n| env[*n]).collect();
    let mut ids: HashMap<String, usize> = names.iter().enumerate().map(|(i, n)| ((*n).clone(), g.var(i))).collect();
    // The test knows a constant's value by its leaf's tokens.
    let leaves: HashMap<String, f64> = consts
        .iter()
        .map(|(path, v)| {
            let path: syn::Path = syn::parse_str(path).expect("a path");
            (crate::symbolic::const_leaf(&path).to_string(), *v)
        })
        .collect();
    let leaf = |t: &proc_macro2::TokenStream| leaves[&t.to_string()];
    let mut out = Env::new();
    for stmt in order {
        match stmt {
            StmtIr::Let(i) => {
                let id = g.lower(&lets[*i].1, &ids);
                ids.insert(lets[*i].0.to_string(), id);
            }
            StmtIr::Assign(i) => {
                let id = g.lower(assigns[*i].1, &ids);
                out.insert(assigns[*i].0.clone(), g.evaluate(id, &values, &leaf));
            }
        }
    }
    out
}

fn agree(what: &str, a: &Env, b: &Env) -> bool {
    assert_eq!(a.len(), b.len(), "{what}: the same statements");
    let mut finite = true;
    for (name, v) in a {
        let w = b[name];
        if !v.is_finite() {
            finite = false;
            continue;
        }
        assert!((v - w).abs() <= 1e-12 * (1.0 + v.abs()), "{what} `{name}`: {v} from the source, {w} lowered");
    }
    finite
}

#[test]
fn the_workspace_models_are_accepted_and_lowered_faithfully() {
    let mut seed = 5_u64;
    let mut next = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        0.2 + 0.7 * ((seed >> 11) as f64 / (1u64 << 53) as f64)
    };
    let (mut models, mut compared) = (0, 0);
    for dir in ["models/src", "examples/src", "tests/tests", "tests/user-crate"] {
        for (file, body) in workspace_models(dir) {
            // Templates of `macro_rules!` hold `$` placeholders, and the ui cases are mistakes.
            if body.to_string().contains('$') || file.contains("/ui/") {
                continue;
            }
            let decl = syn::parse2::<crate::ast::ModelDecl>(body).unwrap_or_else(|e| panic!("{file}: {e}"));
            let model = crate::check::check(decl).unwrap_or_else(|e| panic!("{file}: {e}"));
            models += 1;
            let decl = &model.decl;
            for _ in 0..20 {
                let mut env = Env::new();
                let names = decl.states.iter().chain(&decl.inputs).map(|v| &v.name);
                for name in names.chain(decl.params.iter().map(|p| &p.var.name)) {
                    env.insert(name.to_string(), next());
                }
                let mut consts = Env::new();
                let process = decl.process.as_ref().expect("a process");
                if let Discretisation::Discrete { dt } = &process.kind {
                    env.insert(dt.to_string(), 0.1);
                }
                let assigns: Vec<(String, &Ex)> =
                    decl.states.iter().map(|s| s.name.to_string()).zip(&model.process.equations).collect();
                let a = run_source(&process.body, env.clone(), &mut consts, &mut next);
                let b = run_lowered(
                    &model.process.lets,
                    &assigns,
                    &model.process.order,
                    env.clone(),
                    &mut consts,
                    &mut next,
                );
                let c = run_graph(&model.process.lets, &assigns, &model.process.order, &env, &consts);
                agree(&format!("{file} process, graph"), &a, &c);
                compared += usize::from(agree(&format!("{file} process"), &a, &b));
                for (obs, ir) in decl.observations.iter().zip(&model.observations) {
                    let mut env = env.clone();
                    for d in &obs.data {
                        env.insert(d.to_string(), next());
                    }
                    let assigns: Vec<(String, &Ex)> = ir.outputs.iter().map(|(v, e)| (v.name.to_string(), e)).collect();
                    let a = run_source(&obs.body, env.clone(), &mut consts, &mut next);
                    let b = run_lowered(&ir.lets, &assigns, &ir.order, env.clone(), &mut consts, &mut next);
                    let c = run_graph(&ir.lets, &assigns, &ir.order, &env, &consts);
                    agree(&format!("{file} {}, graph", obs.name), &a, &c);
                    compared += usize::from(agree(&format!("{file} {}", obs.name), &a, &b));
                }
            }
        }
    }
    assert!(models >= 15, "only {models} models found");
    assert!(compared >= 400, "only {compared} finite comparisons");
}

/// An expression that a `macro_rules!` substitutes arrives in an invisible group; it is lowered
/// as if parenthesised.
#[test]
fn an_invisible_group_is_lowered_as_parentheses() {
    use proc_macro2::{Delimiter, Group};
    let group = Group::new(Delimiter::None, quote::quote!(v + 1.0));
    let body = quote::quote! {
        model M {
            states { x }
            inputs { v }
            process(dt) { x = x * #group; }
        }
    };
    let decl = syn::parse2::<crate::ast::ModelDecl>(body).expect("parses");
    let model = crate::check::check(decl).unwrap_or_else(|e| panic!("{e}"));
    let env: Env = [("x", 2.0), ("v", 3.0), ("dt", 0.1)].map(|(k, v)| (k.to_string(), v)).into();
    let mut consts = Env::new();
    let value = lowered(&model.process.equations[0], &env, &mut consts, &mut || 0.0);
    assert_eq!(value, 2.0 * (3.0 + 1.0), "x * (v + 1), not x * v + 1");
}
