//! Expansion: a checked model to Rust items. It emits typed structs, one generic function per
//! process and observation model holding the user's equations, and per filter a spec type and
//! aliases of the runtime's `Ekf`. It never reports user errors; `check` has run.

use crate::ast::{Discretisation, Jacobians, Var};
use crate::ir::*;
use crate::symbolic::{Graph, Id, node_name};
use proc_macro2::{Literal, TokenStream};
use quote::{ToTokens, format_ident, quote, quote_spanned};
use std::collections::HashMap;
use syn::spanned::Spanned;
use syn::{Attribute, Ident};

/// The runtime's hidden module, named by absolute path so expansion works from any crate.
fn rt() -> TokenStream {
    quote!(::estimator_core::__private)
}

fn lit(n: usize) -> Literal {
    Literal::usize_unsuffixed(n)
}

pub fn expand(model: &Model) -> TokenStream {
    let decl = &model.decl;
    let rt = rt();
    let vis = &decl.vis;
    let name = &decl.name;
    let docs = &decl.docs;
    let state_ty = format_ident!("{}State", name);
    let input_ty = format_ident!("{}Input", name);
    let params_ty = format_ident!("{}Params", name);
    let noise_ty = format_ident!("{}Noise", name);
    let (nx, nu, np) = (lit(decl.states.len()), lit(decl.inputs.len()), lit(decl.params.len()));

    let fields = |vars: &[&Var]| vars.iter().map(|v| Field::of(v)).collect::<Vec<_>>();
    let states: Vec<&Var> = decl.states.iter().collect();
    let inputs: Vec<&Var> = decl.inputs.iter().collect();
    let params: Vec<&Var> = decl.params.iter().map(|p| &p.var).collect();
    let nominal: Vec<TokenStream> = decl.params.iter().map(|p| p.nominal.to_token_stream()).collect();

    let state_struct = named_struct(vis, &state_ty, &format!("The state of [`{name}`]."), &fields(&states), None);
    let input_struct =
        named_struct(vis, &input_ty, &format!("The inputs of [`{name}`]: known signals."), &fields(&inputs), None);
    let params_struct = named_struct(
        vis,
        &params_ty,
        &format!("The parameters of [`{name}`]; `Default` gives the declared nominal values."),
        &fields(&params),
        Some(nominal),
    );

    let process = expand_process(model);
    let linearise_process = expand_process_linearisation(model);
    let observations = model.observations.iter().zip(&decl.observations).map(|(o, d)| expand_observation(model, o, d));
    let noise_fields: Vec<Ident> =
        decl.observations.iter().map(|o| format_ident!("{}", snake_case(&o.name.to_string()))).collect();
    let noise_types: Vec<&Ident> = decl.observations.iter().map(|o| &o.name).collect();
    let noise_docs: Vec<String> =
        decl.observations.iter().map(|o| format!("Standard deviation of each output of [`{}`].", o.name)).collect();
    let filters = model.filters.iter().zip(&decl.filters).map(|(f, d)| expand_filter(model, f, d));
    let name_str = name.to_string();
    let rotations = decl.rotations().map(|(_, start)| lit(start));
    // What the step is of the continuous system (see `Model::STEP`): an RK4 step its flow, an
    // Euler step x + dt g, a discrete `process(dt)` a map.
    let step = match decl.process.as_ref().map(|p| &p.kind) {
        Some(crate::ast::Discretisation::Rk4) => quote!(#rt::StepKind::Flow),
        Some(crate::ast::Discretisation::Euler) => quote!(#rt::StepKind::Euler),
        _ => quote!(#rt::StepKind::Map),
    };

    let model_doc = docs.is_empty().then(|| {
        let doc = format!("The model `{name}`, as declared.");
        quote!(#[doc = #doc])
    });
    quote! {
        #(#docs)*
        #model_doc
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
        #vis struct #name;

        #state_struct
        #input_struct
        #params_struct

        #[doc = concat!("Measurement noise of every observation model of [`", #name_str, "`].")]
        #[derive(Debug, Clone, Copy, PartialEq, Default)]
        #vis struct #noise_ty {
            #( #[doc = #noise_docs] pub #noise_fields: #noise_types, )*
        }

        impl #rt::Model<#nx, #nu, #np> for #name {
            const NAME: &'static str = #name_str;
            type State = #state_ty;
            type Input = #input_ty;
            type Params = #params_ty;
            type Noise = #noise_ty;
            #process
            #linearise_process
            const ROTATIONS: &'static [usize] = &[#(#rotations),*];
            const STEP: #rt::StepKind = #step;
            fn validate_noise(noise: &#noise_ty) -> ::core::result::Result<(), #rt::EstimatorError> {
                #( #rt::check_observation_noise(&noise.#noise_fields)?; )*
                Ok(())
            }
        }

        #(#observations)*
        #(#filters)*
    }
}

/// One named `f64` field of a generated struct.
struct Field {
    name: Ident,
    docs: Vec<Attribute>,
    angle: bool,
    positive: bool,
}

impl Field {
    fn of(v: &Var) -> Self {
        Field { name: v.name.clone(), docs: v.docs.clone(), angle: v.angle.is_some(), positive: v.positive.is_some() }
    }
}

/// A struct of named `f64` fields with index constants and its `NamedVector` impl.
fn named_struct(
    vis: &syn::Visibility,
    ty: &Ident,
    doc: &str,
    fields: &[Field],
    default: Option<Vec<TokenStream>>,
) -> TokenStream {
    let rt = rt();
    let k = lit(fields.len());
    let names: Vec<&Ident> = fields.iter().map(|f| &f.name).collect();
    let name_strs: Vec<String> = names.iter().map(|n| n.to_string()).collect();
    // A field the declaration leaves undocumented still gets a line, so that a crate with
    // `#![deny(missing_docs)]` can declare models without documenting every name.
    let docs: Vec<Vec<Attribute>> = fields
        .iter()
        .map(|f| match f.docs.is_empty() {
            true => {
                let doc = format!("`{}`, as declared in the model.", f.name);
                vec![syn::parse_quote!(#[doc = #doc])]
            }
            false => f.docs.clone(),
        })
        .collect();
    let angles = fields.iter().map(|f| f.angle);
    // Only a struct with a `#[positive]` output says so; the others keep the trait's default.
    let positive = fields.iter().any(|f| f.positive).then(|| {
        let flags = fields.iter().map(|f| f.positive);
        quote!(const POSITIVE: [bool; #k] = [#(#flags),*];)
    });
    let idx: Vec<Literal> = (0..fields.len()).map(lit).collect();
    let consts: Vec<Ident> = names.iter().map(|n| format_ident!("{}", n.to_string().to_uppercase())).collect();
    let const_docs = name_strs.iter().map(|n| format!("Index of `{n}` in the vector form."));
    let (derive_default, default_impl) = match default {
        None => (quote!(Default,), quote!()),
        Some(values) => (
            quote!(),
            quote! {
                impl ::core::default::Default for #ty {
                    fn default() -> Self {
                        Self { #( #names: #values, )* }
                    }
                }
            },
        ),
    };
    // Spanned at the declared name, so that a clash with another item points at it.
    let definition = quote_spanned! {ty.span()=>
        #[doc = #doc]
        #[derive(Debug, Clone, Copy, PartialEq, #derive_default)]
        #vis struct #ty {
            #( #(#docs)* pub #names: f64, )*
        }
    };
    quote! {
        #definition

        impl #ty {
            #( #[doc = #const_docs] pub const #consts: usize = #idx; )*
            /// Number of components.
            pub const DIM: usize = #k;
        }

        impl #rt::NamedVector<#k> for #ty {
            const NAMES: [&'static str; #k] = [#(#name_strs),*];
            const ANGLES: [bool; #k] = [#(#angles),*];
            #positive
            fn to_vector(&self) -> #rt::SVector<f64, #k> {
                <#rt::SVector<f64, #k>>::from([#(self.#names),*])
            }
            #[allow(unused_variables)]
            fn from_vector(v: &#rt::SVector<f64, #k>) -> Self {
                Self { #( #names: v[#idx], )* }
            }
        }

        #default_impl
    }
}

/// `let name: __D = source[i];` for each name.
fn bind(names: &[&Ident], source: &Ident) -> TokenStream {
    let idx = (0..names.len()).map(lit);
    quote!( #( let #names: __D = #source[#idx]; )* )
}

fn bind_consts(names: &[&Ident], source: &Ident) -> TokenStream {
    let idx = (0..names.len()).map(lit);
    quote!( #( let #names: __D = <__D as ::core::convert::From<f64>>::from(#source[#idx]); )* )
}

/// Names whose `sin()` and `cos()` both appear in a body: they are computed once, by `sin_cos`,
/// as an expert would (a dual sine costs a libm `sincos` either way). `let` names are left out, so
/// the hoisted pair can sit at the top of the body.
fn sin_cos_hoists<'a>(exprs: impl Iterator<Item = &'a Ex>, lets: &[(Ident, Ex)]) -> Vec<Ident> {
    fn walk(ex: &Ex, found: &mut Vec<(Ident, bool)>) {
        match ex {
            Ex::Neg(e) | Ex::Paren(e) => walk(e, found),
            Ex::Binary(l, _, r) => {
                walk(l, found);
                walk(r, found);
            }
            Ex::Method { receiver, method, args, .. } => {
                if let Ex::Var(v) = receiver.as_ref()
                    && (method == "sin" || method == "cos")
                {
                    found.push((v.clone(), method == "sin"));
                }
                walk(receiver, found);
                args.iter().for_each(|a| walk(a, found));
            }
            Ex::Var(_) | Ex::Const(_) | Ex::Float(_) | Ex::Int(_) => {}
        }
    }
    let mut found = Vec::new();
    exprs.for_each(|e| walk(e, &mut found));
    let mut out: Vec<Ident> = Vec::new();
    for (v, _) in &found {
        let both = found.iter().any(|(w, sin)| w == v && *sin) && found.iter().any(|(w, sin)| w == v && !*sin);
        if both && !lets.iter().any(|(l, _)| l == v) && !out.contains(v) {
            out.push(v.clone());
        }
    }
    out
}

/// Moves the subexpressions that read only inputs, parameters and constants out of a continuous
/// model's derivative, so that RK4 evaluates them once per step instead of once per stage. Inputs and
/// parameters (estimated ones too) are constant within a step, so this changes no value.
fn hoist_invariants(ex: &Ex, invariant_var: &dyn Fn(&Ident) -> bool, hoisted: &mut Vec<(Ident, Ex)>) -> Ex {
    fn invariant(ex: &Ex, var: &dyn Fn(&Ident) -> bool) -> bool {
        match ex {
            Ex::Var(v) => var(v),
            Ex::Const(_) | Ex::Float(_) | Ex::Int(_) => true,
            Ex::Neg(e) | Ex::Paren(e) => invariant(e, var),
            Ex::Binary(l, _, r) => invariant(l, var) && invariant(r, var),
            Ex::Method { receiver, args, .. } => invariant(receiver, var) && args.iter().all(|a| invariant(a, var)),
        }
    }
    let leaf = matches!(ex, Ex::Var(_) | Ex::Const(_) | Ex::Float(_) | Ex::Int(_));
    if !leaf && invariant(ex, invariant_var) {
        let name = format_ident!("__invariant_{}", hoisted.len());
        hoisted.push((name.clone(), ex.clone()));
        return Ex::Var(name);
    }
    let mut go = |e: &Ex| Box::new(hoist_invariants(e, invariant_var, hoisted));
    match ex {
        Ex::Neg(e) => Ex::Neg(go(e)),
        Ex::Paren(e) => Ex::Paren(go(e)),
        Ex::Binary(l, op, r) => Ex::Binary(go(l), *op, go(r)),
        Ex::Method { receiver, method, kind, args } => {
            let receiver = go(receiver);
            let args = args
                .iter()
                .map(|a| if *kind == MethodKind::Int || *kind == MethodKind::Const { a.clone() } else { *go(a) })
                .collect();
            Ex::Method { receiver, method: method.clone(), kind: *kind, args }
        }
        other => other.clone(),
    }
}

fn emit_hoists(hoisted: &[Ident]) -> TokenStream {
    let rt = rt();
    let (sins, coss): (Vec<Ident>, Vec<Ident>) =
        hoisted.iter().map(|v| (format_ident!("__sin_{}", v), format_ident!("__cos_{}", v))).unzip();
    quote!( #( let (#sins, #coss): (__D, __D) = #rt::DualNum::sin_cos(&#hoisted); )* )
}

fn emit(ex: &Ex, hoisted: &[Ident]) -> TokenStream {
    let rt = rt();
    let emit = |e: &Ex| emit(e, hoisted);
    match ex {
        Ex::Var(i) => quote!(#i),
        Ex::Const(p) => quote_spanned!(p.span()=> <__D as ::core::convert::From<f64>>::from(#p)),
        Ex::Float(f) => quote_spanned!(f.span()=> <__D as ::core::convert::From<f64>>::from(#f)),
        Ex::Int(i) => quote!(#i),
        Ex::Neg(e) => {
            let e = emit(e);
            quote!((-#e))
        }
        Ex::Paren(e) => {
            let e = emit(e);
            quote!((#e))
        }
        Ex::Binary(l, op, r) => {
            let (l, r) = (emit(l), emit(r));
            quote!((#l #op #r))
        }
        Ex::Method { receiver, method, .. }
            if matches!(receiver.as_ref(), Ex::Var(v) if hoisted.contains(v))
                && (method == "sin" || method == "cos") =>
        {
            let Ex::Var(v) = receiver.as_ref() else { unreachable!("matched above") };
            let hoisted = format_ident!("__{}_{}", method, v, span = method.span());
            quote!(#hoisted)
        }
        Ex::Method { receiver, method, kind, args } => {
            let receiver = emit(receiver);
            let args = args.iter().map(|a| match (kind, a) {
                // `powf` and `log` take a plain f64 constant.
                (MethodKind::Const, Ex::Float(f)) => quote!(#f),
                (MethodKind::Const, Ex::Const(p)) => quote!(#p),
                _ => emit(a),
            });
            match kind {
                MethodKind::Signed => {
                    quote_spanned!(method.span()=> #rt::Signed::#method(&#receiver))
                }
                // num-dual differentiates atan2 through atan(y / x), NaN wherever x = 0.
                _ if method == "atan2" => quote_spanned!(method.span()=> #rt::atan2(#receiver #(, #args)*)),
                // num-dual's tanh is sinh / cosh, NaN beyond |x| = 710.
                _ if method == "tanh" => quote_spanned!(method.span()=> #rt::tanh(#receiver)),
                _ => quote_spanned!(method.span()=> #rt::DualNum::#method(&#receiver #(, #args)*)),
            }
        }
    }
}

fn emit_lets(lets: &[(Ident, Ex)], i: usize, hoisted: &[Ident]) -> TokenStream {
    let (name, ex) = &lets[i];
    let ex = emit(ex, hoisted);
    quote!(let #name: __D = #ex;)
}

fn expand_process(model: &Model) -> TokenStream {
    let decl = &model.decl;
    let rt = rt();
    let (nx, nu, np) = (lit(decl.states.len()), lit(decl.inputs.len()), lit(decl.params.len()));
    let process = decl.process.as_ref().expect("checked");
    let states: Vec<&Ident> = decl.states.iter().map(|s| &s.name).collect();
    let inputs: Vec<&Ident> = decl.inputs.iter().map(|s| &s.name).collect();
    let params: Vec<&Ident> = decl.params.iter().map(|p| &p.var.name).collect();
    let next: Vec<Ident> = states.iter().map(|s| format_ident!("__next_{}", s)).collect();
    // In continuous time, what reads only inputs and parameters is computed once per step.
    let mut invariants: Vec<(Ident, Ex)> = Vec::new();
    let (lets, equations): (Vec<(Ident, Ex)>, Vec<Ex>) = if matches!(process.kind, Discretisation::Discrete { .. }) {
        (model.process.lets.clone(), model.process.equations.clone())
    } else {
        let outside = |v: &Ident| inputs.contains(&v) || params.contains(&v);
        let lets = model
            .process
            .lets
            .iter()
            .map(|(n, e)| (n.clone(), hoist_invariants(e, &outside, &mut invariants)))
            .collect();
        let equations =
            model.process.equations.iter().map(|e| hoist_invariants(e, &outside, &mut invariants)).collect();
        (lets, equations)
    };
    let invariant_lets = invariants.iter().map(|(n, e)| {
        let e = emit(e, &[]);
        quote!(let #n: __D = #e;)
    });
    let ir = &model.process;
    let hoisted = sin_cos_hoists(equations.iter().chain(lets.iter().map(|l| &l.1)), &lets);
    let hoists = emit_hoists(&hoisted);
    let body = ir.order.iter().map(|s| match s {
        StmtIr::Let(i) => emit_lets(&lets, *i, &hoisted),
        StmtIr::Assign(i) => {
            let (n, ex) = (&next[*i], emit(&equations[*i], &hoisted));
            quote!(let #n: __D = #ex;)
        }
    });
    let (x, u, p) = (format_ident!("__x"), format_ident!("__u"), format_ident!("__p"));
    let bind_states = bind(&states, &x);
    let bind_inputs = bind(&inputs, &u);
    let bind_params = bind(&params, &p);
    let ret = quote!(<#rt::SVector<__D, #nx>>::from([#(#next),*]));
    let inner = match &process.kind {
        Discretisation::Discrete { dt } => quote! {
            #bind_states
            let #dt: __D = <__D as ::core::convert::From<f64>>::from(__dt);
            #hoists
            #(#body)*
            #ret
        },
        kind => {
            let integrator = match kind {
                Discretisation::Euler => format_ident!("euler"),
                _ => format_ident!("rk4"),
            };
            quote! {
                #rt::#integrator(#x, __dt, |#x: &#rt::SVector<__D, #nx>| {
                    #bind_states
                    #hoists
                    #(#body)*
                    #ret
                })
            }
        }
    };
    quote! {
        #[allow(unused_variables, non_snake_case, unused_parens, clippy::all)]
        fn process<__D: #rt::ModelScalar>(
            #x: &#rt::SVector<__D, #nx>,
            #u: &#rt::SVector<__D, #nu>,
            #p: &#rt::SVector<__D, #np>,
            __dt: f64,
        ) -> #rt::SVector<__D, #nx> {
            #bind_inputs
            #bind_params
            #(#invariant_lets)*
            #inner
        }
    }
}

fn expand_observation(model: &Model, ir: &ObservationIr, obs: &crate::ast::ObservationDecl) -> TokenStream {
    let decl = &model.decl;
    let rt = rt();
    let vis = &decl.vis;
    let name = &obs.name;
    let data_ty = format_ident!("{}Data", name, span = name.span());
    let noise_ty = format_ident!("{}Noise", decl.name);
    let noise_field = format_ident!("{}", snake_case(&name.to_string()));
    let (nx, np) = (lit(decl.states.len()), lit(decl.params.len()));
    let (nz, nd) = (lit(ir.outputs.len()), lit(obs.data.len()));
    let states: Vec<&Ident> = decl.states.iter().map(|s| &s.name).collect();
    let params: Vec<&Ident> = decl.params.iter().map(|p| &p.var.name).collect();
    let data: Vec<&Ident> = obs.data.iter().collect();
    let outs: Vec<Ident> = ir.outputs.iter().map(|(v, _)| format_ident!("__out_{}", v.name)).collect();
    let hoisted = sin_cos_hoists(ir.outputs.iter().map(|o| &o.1).chain(ir.lets.iter().map(|l| &l.1)), &ir.lets);
    let hoists = emit_hoists(&hoisted);
    let body = ir.order.iter().map(|s| match s {
        StmtIr::Let(i) => emit_lets(&ir.lets, *i, &hoisted),
        StmtIr::Assign(i) => {
            let (n, ex) = (&outs[*i], emit(&ir.outputs[*i].1, &hoisted));
            quote!(let #n: __D = #ex;)
        }
    });
    let (x, p, d) = (format_ident!("__x"), format_ident!("__p"), format_ident!("__data"));
    let bind_states = bind(&states, &x);
    let bind_params = bind(&params, &p);
    let bind_data = bind_consts(&data, &d);
    let out_fields: Vec<Field> = ir.outputs.iter().map(|(v, _)| Field::of(v)).collect();
    let data_fields: Vec<Field> =
        data.iter().map(|n| Field { name: (*n).clone(), docs: vec![], angle: false, positive: false }).collect();
    let meas_doc =
        format!("A measurement of observation `{name}` of [`{}`] (also its noise, as standard deviations).", decl.name);
    let meas_struct = named_struct(vis, name, &meas_doc, &out_fields, None);
    let data_struct = named_struct(
        vis,
        &data_ty,
        &format!("The per-measurement data of observation [`{name}`]."),
        &data_fields,
        None,
    );
    let name_str = name.to_string();
    let docs = &obs.docs;
    let linearise = expand_observation_linearisation(model, ir, obs);
    quote! {
        #(#docs)*
        #meas_struct
        #data_struct

        impl #name {
            /// This observation as a value, for the calls that must be told which observation to
            /// use (the replay's `observation`, `identifiability`): its sizes are inferred from it.
            pub const fn observed() -> #rt::Observed<#name, #nz, #nd> {
                #rt::Observed::new()
            }
        }

        impl #rt::Observation<#nx, #np, #nz, #nd> for #name {
            const NAME: &'static str = #name_str;
            type Data = #data_ty;
            type Noise = #noise_ty;
            fn noise_std(noise: &#noise_ty) -> Self {
                noise.#noise_field
            }
            #[allow(unused_variables, non_snake_case, unused_parens, clippy::all)]
            fn observe<__D: #rt::ModelScalar>(
                #x: &#rt::SVector<__D, #nx>,
                #p: &#rt::SVector<__D, #np>,
                #d: &#rt::SVector<f64, #nd>,
            ) -> #rt::SVector<__D, #nz> {
                #bind_states
                #bind_params
                #bind_data
                #hoists
                #(#body)*
                <#rt::SVector<__D, #nz>>::from([#(#outs),*])
            }
            #linearise
        }
    }
}

fn expand_filter(model: &Model, ir: &FilterIr, filter: &crate::ast::FilterDecl) -> TokenStream {
    let decl = &model.decl;
    let rt = rt();
    let vis = &decl.vis;
    let model_name = &decl.name;
    let name = &filter.name;
    let spec = format_ident!("{}Spec", name);
    let augmented = format_ident!("{}Augmented", name);
    let init = format_ident!("{}Init", name);
    let (nx, nu, np) = (lit(decl.states.len()), lit(decl.inputs.len()), lit(decl.params.len()));
    let mut fields: Vec<Field> = decl.states.iter().map(Field::of).collect();
    fields.extend(ir.estimated.iter().map(|&i| Field::of(&decl.params[i].var)));
    let m = lit(fields.len());
    let estimated = ir.estimated.iter().map(|&i| lit(i));
    let docs = &filter.docs;
    let name_str = name.to_string();
    let estimated_list = if ir.estimated.is_empty() {
        "no parameter".to_string()
    } else {
        ir.estimated.iter().map(|&i| format!("`{}`", decl.params[i].var.name)).collect::<Vec<_>>().join(", ")
    };
    let spec_doc = format!("The filter specification behind [`{name}`].");
    let input_ty = format_ident!("{}Input", model_name);
    let params_ty = format_ident!("{}Params", model_name);
    let noise_ty = format_ident!("{}Noise", model_name);
    let rotations: Vec<(&Ident, usize)> = decl.rotations().collect();
    // How each mean component is held: the states as they are (a quaternion's four too), then the
    // estimated parameters through their domain's map.
    let transforms: Vec<TokenStream> = decl
        .states
        .iter()
        .map(|_| quote!(#rt::Transform::Identity))
        .chain(ir.estimated.iter().map(|&i| match decl.params[i].domain {
            None => quote!(#rt::Transform::Identity),
            Some(crate::ast::Domain::Positive) => quote!(#rt::Transform::Log),
            Some(crate::ast::Domain::Bounded(lo, hi)) => {
                let (lo, hi) = (Literal::f64_suffixed(lo), Literal::f64_suffixed(hi));
                quote!(#rt::Transform::Logit { lo: #lo, hi: #hi })
            }
        }))
        .collect();
    // One `Ekf` either way. With rotations its mean holds each quaternion whole and its
    // covariance, standard deviations and noise are per degree of freedom (`...Tangent`, where a
    // rotation `q` is `q_x, q_y, q_z` in rad); without, one augmented vector serves both.
    let (filter_impl, alias_ty, alias_doc, init_doc, init_ty, structs) = if rotations.is_empty() {
        let aug_doc = format!(
            "The augmented state of filter [`{name}`]: the states of [`{model_name}`], then the parameters it estimates."
        );
        (
            quote! {
                impl #rt::Filter<#nx, #nu, #np, #m, #m> for #spec {
                    const NAME: &'static str = #name_str;
                    type Model = #model_name;
                    type Augmented = #augmented;
                    type Tangent = #augmented;
                    const ESTIMATED: &'static [usize] = &[#(#estimated),*];
                    const TRANSFORMS: &'static [#rt::Transform] = &[#(#transforms),*];
                }
            },
            quote!(::estimator_core::Ekf<#spec, #nx, #nu, #np, #m, #m>),
            format!("An EKF of [`{model_name}`] that estimates {estimated_list} beside the states."),
            format!("How filter [`{name}`] starts."),
            quote!(::estimator_core::Init<#augmented, #input_ty, #params_ty, #noise_ty>),
            named_struct(vis, &augmented, &aug_doc, &fields, None),
        )
    } else {
        let tangent = format_ident!("{}Tangent", name);
        let n = lit(fields.len() - rotations.len());
        let mut tangent_fields = Vec::new();
        let mut i = 0;
        while i < fields.len() {
            match rotations.iter().find(|r| r.1 == i) {
                Some((rotation, _)) => {
                    let doc: Attribute = syn::parse_quote!(#[doc = "Rotation about this body axis [rad]."]);
                    tangent_fields.extend(["x", "y", "z"].iter().map(|a| Field {
                        name: Ident::new(&format!("{rotation}_{a}"), rotation.span()),
                        docs: vec![doc.clone()],
                        angle: false,
                        positive: false,
                    }));
                    i += 4;
                }
                None => {
                    let f = &fields[i];
                    tangent_fields.push(Field {
                        name: f.name.clone(),
                        docs: f.docs.clone(),
                        angle: f.angle,
                        positive: false,
                    });
                    i += 1;
                }
            }
        }
        let aug_doc = format!(
            "The mean of filter [`{name}`]: the states of [`{model_name}`] (each rotation's quaternion whole), then the parameters it estimates."
        );
        let tangent_doc = format!(
            "A vector on the tangent space of filter [`{name}`]: its standard deviations, noise and errors, one field per degree of freedom (a rotation's three in rad about the body axes)."
        );
        let aug_struct = named_struct(vis, &augmented, &aug_doc, &fields, None);
        let tangent_struct = named_struct(vis, &tangent, &tangent_doc, &tangent_fields, None);
        (
            quote! {
                impl #rt::Filter<#nx, #nu, #np, #m, #n> for #spec {
                    const NAME: &'static str = #name_str;
                    type Model = #model_name;
                    type Augmented = #augmented;
                    type Tangent = #tangent;
                    const ESTIMATED: &'static [usize] = &[#(#estimated),*];
                    const TRANSFORMS: &'static [#rt::Transform] = &[#(#transforms),*];
                }
            },
            quote!(::estimator_core::Ekf<#spec, #nx, #nu, #np, #m, #n>),
            format!(
                "An error-state EKF of [`{model_name}`] that estimates {estimated_list} beside the states; P is on the tangent space."
            ),
            format!("How filter [`{name}`] starts: the mean per component, the rest per degree of freedom."),
            quote!(::estimator_core::Init<#augmented, #input_ty, #params_ty, #noise_ty, #tangent>),
            quote!(#aug_struct #tangent_struct),
        )
    };
    quote! {
        #structs

        #[doc = #spec_doc]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
        #vis struct #spec;

        #filter_impl

        #(#docs)*
        #[doc = #alias_doc]
        #vis type #name = #alias_ty;

        #[doc = #init_doc]
        #vis type #init = #init_ty;
    }
}

/// `RangeBearing` -> `range_bearing`, `GPS` -> `gps`, `GpsFix` -> `gps_fix`.
pub fn snake_case(name: &str) -> String {
    let chars: Vec<char> = name.chars().collect();
    let mut out = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if c.is_uppercase() {
            let prev_lower = i > 0 && (chars[i - 1].is_lowercase() || chars[i - 1].is_ascii_digit());
            let next_lower = chars.get(i + 1).is_some_and(|n| n.is_lowercase());
            if i > 0 && (prev_lower || (chars[i - 1].is_uppercase() && next_lower)) {
                out.push('_');
            }
            out.extend(c.to_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// The process model's graph, one node per state, over slots x (0..NX), u (NX..NX+NU), p (then
/// NP): a discrete model's f; a continuous model's derivative g, or, if `integrate`, its whole
/// integrator step, so that the step's Jacobian is symbolic and the stages' shared
/// subexpressions (what reads only u and p) are computed once.
fn process_graph(model: &Model, integrate: bool) -> (Graph, Vec<Id>) {
    let decl = &model.decl;
    let process = decl.process.as_ref().expect("checked");
    let (nx, nu) = (decl.states.len(), decl.inputs.len());
    let mut g = Graph::new();
    let mut env: HashMap<String, Id> = HashMap::new();
    for (i, s) in decl.inputs.iter().enumerate() {
        env.insert(s.name.to_string(), g.var(nx + i));
    }
    for (i, p) in decl.params.iter().enumerate() {
        env.insert(p.var.name.to_string(), g.var(nx + nu + i));
    }
    let dt = g.leaf(quote!(__dt));
    let x: Vec<Id> = (0..nx).map(|i| g.var(i)).collect();
    // The body at the states `at`: lets in order, then one expression per state.
    let body = |g: &mut Graph, at: &[Id]| -> Vec<Id> {
        let mut env = env.clone();
        for (s, &id) in decl.states.iter().zip(at) {
            env.insert(s.name.to_string(), id);
        }
        if let Discretisation::Discrete { dt: name } = &process.kind {
            env.insert(name.to_string(), dt);
        }
        for (name, ex) in &model.process.lets {
            let id = g.lower(ex, &env);
            env.insert(name.to_string(), id);
        }
        model.process.equations.iter().map(|ex| g.lower(ex, &env)).collect()
    };
    // x + k * h, per component.
    let step = |g: &mut Graph, x: &[Id], k: &[Id], h: Id| -> Vec<Id> {
        x.iter()
            .zip(k)
            .map(|(&x, &k)| {
                let kh = g.mul(k, h);
                g.add(x, kh)
            })
            .collect()
    };
    let f = match process.kind {
        Discretisation::Discrete { .. } => body(&mut g, &x),
        _ if !integrate => body(&mut g, &x),
        Discretisation::Euler => {
            let k = body(&mut g, &x);
            step(&mut g, &x, &k, dt)
        }
        // The same operations, in the same order, as `integrate::rk4`, so values agree bit for bit.
        Discretisation::Rk4 => {
            let half = {
                let c = g.num(0.5);
                g.mul(c, dt)
            };
            let k1 = body(&mut g, &x);
            let z2 = step(&mut g, &x, &k1, half);
            let k2 = body(&mut g, &z2);
            let z3 = step(&mut g, &x, &k2, half);
            let k3 = body(&mut g, &z3);
            let z4 = step(&mut g, &x, &k3, dt);
            let k4 = body(&mut g, &z4);
            let (two, sixth) = (g.num(2.0), g.num(1.0 / 6.0));
            let weight = g.mul(dt, sixth);
            (0..nx)
                .map(|i| {
                    let mid = g.add(k2[i], k3[i]);
                    let mid = g.mul(mid, two);
                    let sum = g.add(k1[i], mid);
                    let sum = g.add(sum, k4[i]);
                    let inc = g.mul(sum, weight);
                    g.add(x[i], inc)
                })
                .collect()
        }
    };
    (g, f)
}

/// When a Jacobian block of a linearisation is computed.
enum When {
    Always,
    /// All its columns if the flag is true (the inputs' block, when there is input noise).
    Flag(TokenStream),
    /// Column j if `flags[j]` (the parameters' block: only the parameters a filter estimates).
    Flags(TokenStream),
}

/// One Jacobian block: the field it fills, its first slot and its width.
struct Block {
    field: &'static str,
    first: usize,
    width: usize,
    when: When,
}

/// The body of a linearisation: the value and the always-wanted blocks first, then the others
/// inside `if`, so a filter that estimates one of ten parameters computes one column, and what
/// they share with the value is computed once. Structural zeros stay at the zeros `out` starts
/// from. With `dual`, the code is generic over the scalar `__D` (the variables whose slots it
/// marks are `__D`, the rest `f64`), and every entry of `out` is `__D`.
fn emit_linearisation(
    g: &mut Graph,
    outputs: &[Id],
    blocks: &[Block],
    out: &Ident,
    var: &dyn Fn(usize) -> TokenStream,
    dual: Option<&dyn Fn(usize) -> bool>,
) -> TokenStream {
    let rt = rt();
    // The entries (field, row, column, node) of some columns of a block.
    let entries = |g: &mut Graph, block: &Block, columns: std::ops::Range<usize>| -> Vec<(Ident, usize, usize, Id)> {
        let field = format_ident!("{}", block.field);
        let mut entries = Vec::new();
        for j in columns {
            for (i, &f) in outputs.iter().enumerate() {
                if let Some(d) = g.derivative(f, block.first + j).filter(|&d| !g.is_zero(d)) {
                    entries.push((field.clone(), i, j, d));
                }
            }
        }
        entries
    };
    // The assignments of entries; in generic code an `f64` node is lifted to `__D`.
    let assign = |entries: &[(Ident, usize, usize, Id)], duals: Option<&[bool]>| -> TokenStream {
        let mut code = TokenStream::new();
        for (field, i, j, d) in entries {
            let n = node_name(*d);
            let value = match duals {
                Some(duals) if !duals[*d] => quote!(<__D as ::core::convert::From<f64>>::from(#n)),
                _ => quote!(#n),
            };
            let index = if field == "value" {
                let i = lit(*i);
                quote!([#i])
            } else {
                let (i, j) = (lit(*i), lit(*j));
                quote!([(#i, #j)])
            };
            code.extend(quote!(#out.#field #index = #value;));
        }
        code
    };
    let mut wanted: Vec<(Ident, usize, usize, Id)> =
        outputs.iter().enumerate().map(|(i, &f)| (format_ident!("value"), i, 0, f)).collect();
    for block in blocks.iter().filter(|b| matches!(b.when, When::Always)) {
        wanted.extend(entries(g, block, 0..block.width));
    }
    // The optional blocks' entries, each group under its flag: every derivative exists after
    // this, so the graph's dual nodes are known once.
    let mut optional = Vec::new();
    for block in blocks {
        let groups: Vec<(TokenStream, std::ops::Range<usize>)> = match &block.when {
            When::Always => continue,
            When::Flag(flag) => vec![(flag.clone(), 0..block.width)],
            When::Flags(flags) => (0..block.width)
                .map(|j| {
                    let jl = lit(j);
                    (quote!(#flags[#jl]), j..j + 1)
                })
                .collect(),
        };
        for (flag, columns) in groups {
            let group = entries(g, block, columns);
            if !group.is_empty() {
                optional.push((flag, group));
            }
        }
    }
    let duals = dual.map(|dual| g.duals(dual));
    let needed: Vec<Id> = wanted.iter().map(|e| e.3).collect();
    let (mut code, available) = g.emit(&needed, &[], &rt, var, duals.as_deref());
    code.extend(assign(&wanted, duals.as_deref()));
    for (flag, group) in optional {
        let reads: Vec<Id> = group.iter().map(|e| e.3).collect();
        let (lets, _) = g.emit(&reads, &available, &rt, var, duals.as_deref());
        let assignments = assign(&group, duals.as_deref());
        code.extend(quote!(if #flag { #lets #assignments }));
    }
    code
}

/// A linearisation's body twice from one graph: at `f64`, and generic over the scalar `__D`, in
/// which the variables whose slots `dual` marks are `__D` (the inputs and data stay `f64`).
/// `body(scalar, code)` wraps the assignments of `__out` into the function's body.
fn linearisation_bodies(
    g: Graph,
    outputs: &[Id],
    blocks: &[Block],
    var: &dyn Fn(usize) -> TokenStream,
    dual: &dyn Fn(usize) -> bool,
    body: &dyn Fn(TokenStream, TokenStream) -> TokenStream,
) -> (TokenStream, TokenStream) {
    let out = format_ident!("__out");
    let mut generic = g.clone();
    let mut g = g;
    let plain = emit_linearisation(&mut g, outputs, blocks, &out, var, None);
    let dual = emit_linearisation(&mut generic, outputs, blocks, &out, var, Some(dual));
    (body(quote!(f64), plain), body(quote!(__D), dual))
}

/// `linearise_process` (f, J, Ju, Jp as straight-line code) and `STILL`.
fn expand_process_linearisation(model: &Model) -> TokenStream {
    let decl = &model.decl;
    let rt = rt();
    let (nx, nu, np) = (decl.states.len(), decl.inputs.len(), decl.params.len());
    let (nxl, nul, npl) = (lit(nx), lit(nu), lit(np));
    let sig = quote! {
        fn linearise_process(
            __x: &#rt::SVector<f64, #nxl>,
            __u: &#rt::SVector<f64, #nul>,
            __p: &#rt::SVector<f64, #npl>,
            __dt: f64,
            __input: bool,
            __params: &[bool; #npl],
        ) -> #rt::ProcessLinearisation<#nxl, #nul, #npl>
    };
    if decl.jacobians == Jacobians::Autodiff {
        return quote! {
            #sig { #rt::autodiff::linearise_process::<Self, #nxl, #nul, #npl>(__x, __u, __p, __dt, __input, __params) }
        };
    }
    // A continuous model's stages are composed numerically unless the model asks for the step
    // unrolled: measured faster (see docs/performance.md).
    let kind = &decl.process.as_ref().expect("checked").kind;
    let stages = !matches!(kind, Discretisation::Discrete { .. }) && decl.jacobians == Jacobians::Symbolic;
    let (g, f) = process_graph(model, !stages);
    // Still: the step is x_i itself, or the derivative is zero.
    let still: Vec<bool> = (0..nx).map(|i| if stages { g.is_zero(f[i]) } else { g.is_var(f[i], i) }).collect();
    let x = if stages { quote!(__z) } else { quote!(__x) };
    let var = slots(vec![(x.clone(), nx), (quote!(__u), nu), (quote!(__p), np)]);
    let blocks = [
        Block { field: "state", first: 0, width: nx, when: When::Always },
        Block { field: "input", first: nx, width: nu, when: When::Flag(quote!(__input)) },
        Block { field: "params", first: nx + nu, width: np, when: When::Flags(quote!(__params)) },
    ];
    let body = |scalar: TokenStream, code: TokenStream| {
        let body = quote! {
            let mut __out = #rt::ProcessLinearisation::<#nxl, #nul, #npl, #scalar>::zeros();
            #code
            __out
        };
        if !stages {
            return body;
        }
        let integrator =
            if matches!(kind, Discretisation::Euler) { quote!(euler_linearised) } else { quote!(rk4_linearised) };
        quote!(#rt::#integrator(__x, __dt, __input, __params, |#x: &#rt::SVector<#scalar, #nxl>| { #body }))
    };
    // The states and parameters are the batch's dual numbers; the inputs stay `f64`.
    let dual = |slot: usize| slot < nx || slot >= nx + nu;
    let (body, generic) = linearisation_bodies(g, &f, &blocks, &var, &dual, &body);
    quote! {
        const STILL: [bool; #nxl] = [#(#still),*];
        #[allow(unused_variables, unused_mut, clippy::all)]
        #[inline]
        #sig { #body }
        #rt::std_only! {
            #[allow(unused_variables, unused_mut, clippy::all)]
            #[inline]
            fn linearise_process_in<__D: #rt::KernelScalar>(
                __x: &#rt::SVector<__D, #nxl>,
                __u: &#rt::SVector<f64, #nul>,
                __p: &#rt::SVector<__D, #npl>,
                __dt: f64,
                __input: bool,
                __params: &[bool; #npl],
            ) -> ::core::option::Option<#rt::ProcessLinearisation<#nxl, #nul, #npl, __D>> {
                ::core::option::Option::Some({ #generic })
            }
        }
    }
}

/// The code that reads each variable slot: `groups` are (vector, length) in slot order, so slot
/// `k` of the second group is `vector[k - first length]`.
fn slots(groups: Vec<(TokenStream, usize)>) -> impl Fn(usize) -> TokenStream {
    move |slot| {
        let mut i = slot;
        for (v, len) in &groups {
            if i < *len {
                let i = lit(i);
                return quote!(#v[#i]);
            }
            i -= len;
        }
        unreachable!("slot {slot} beyond the variables")
    }
}

/// An observation's `linearise` (h, H over the states, H over the parameters).
fn expand_observation_linearisation(
    model: &Model,
    ir: &ObservationIr,
    obs: &crate::ast::ObservationDecl,
) -> TokenStream {
    let decl = &model.decl;
    let rt = rt();
    let (nx, np) = (decl.states.len(), decl.params.len());
    let (nxl, npl, nzl, ndl) = (lit(nx), lit(np), lit(ir.outputs.len()), lit(obs.data.len()));
    let sig = quote! {
        fn linearise(
            __x: &#rt::SVector<f64, #nxl>,
            __p: &#rt::SVector<f64, #npl>,
            __data: &#rt::SVector<f64, #ndl>,
            __params: &[bool; #npl],
        ) -> #rt::ObservationLinearisation<#nzl, #nxl, #npl>
    };
    if decl.jacobians == Jacobians::Autodiff {
        return quote! {
            #sig { #rt::autodiff::linearise_observation::<Self, #nxl, #npl, #nzl, #ndl>(__x, __p, __data, __params) }
        };
    }
    let mut g = Graph::new();
    let mut env: HashMap<String, Id> = HashMap::new();
    for (i, s) in decl.states.iter().enumerate() {
        env.insert(s.name.to_string(), g.var(i));
    }
    for (i, p) in decl.params.iter().enumerate() {
        env.insert(p.var.name.to_string(), g.var(nx + i));
    }
    for (i, d) in obs.data.iter().enumerate() {
        let i = lit(i);
        env.insert(d.to_string(), g.leaf(quote!(__data[#i])));
    }
    let mut outputs = vec![0; ir.outputs.len()];
    for s in &ir.order {
        match s {
            StmtIr::Let(i) => {
                let (name, ex) = &ir.lets[*i];
                let id = g.lower(ex, &env);
                env.insert(name.to_string(), id);
            }
            StmtIr::Assign(i) => outputs[*i] = g.lower(&ir.outputs[*i].1, &env),
        }
    }
    let var = slots(vec![(quote!(__x), nx), (quote!(__p), np)]);
    let blocks = [
        Block { field: "state", first: 0, width: nx, when: When::Always },
        Block { field: "params", first: nx, width: np, when: When::Flags(quote!(__params)) },
    ];
    let body = |scalar: TokenStream, code: TokenStream| {
        quote! {
            let mut __out = #rt::ObservationLinearisation::<#nzl, #nxl, #npl, #scalar>::zeros();
            #code
            __out
        }
    };
    // The states and parameters are the batch's dual numbers; the data stay `f64`.
    let (body, generic) = linearisation_bodies(g, &outputs, &blocks, &var, &|_| true, &body);
    quote! {
        #[allow(unused_variables, unused_mut, clippy::all)]
        #[inline]
        #sig { #body }
        #rt::std_only! {
            #[allow(unused_variables, unused_mut, clippy::all)]
            #[inline]
            fn linearise_in<__D: #rt::KernelScalar>(
                __x: &#rt::SVector<__D, #nxl>,
                __p: &#rt::SVector<__D, #npl>,
                __data: &#rt::SVector<f64, #ndl>,
                __params: &[bool; #npl],
            ) -> ::core::option::Option<#rt::ObservationLinearisation<#nzl, #nxl, #npl, __D>> {
                ::core::option::Option::Some({ #generic })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::snake_case;

    /// The noise table's field of an observation, and the hint for an upper-case name.
    #[test]
    fn snake_case_splits_words_acronyms_and_digits() {
        for (name, snake) in [
            ("RangeBearing", "range_bearing"),
            ("Gps", "gps"),
            ("GPSFix", "gps_fix"),
            ("Gps2Fix", "gps2_fix"),
            ("Kt", "kt"),
            ("V", "v"),
            ("already_snake", "already_snake"),
            ("IMU", "imu"),
            ("Gps_Fix", "gps_fix"),
            ("X_Y", "x_y"),
        ] {
            assert_eq!(snake_case(name), snake, "{name}");
        }
    }
}
