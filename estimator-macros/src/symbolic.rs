//! Symbolic differentiation at compile time. A body is lowered to an expression graph in which
//! equal subexpressions are one node (hash-consing), differentiated forward by the chain rule with
//! structural zeros kept out of the graph, and emitted as straight-line `f64` code: the value and
//! every nonzero Jacobian entry, each subexpression computed once.
//!
//! Dual numbers (the runtime's fallback, and the tests' independent check) compute the same
//! derivatives by propagating a derivative vector through every operation at run time; here the
//! zeros are known before the code exists, so they cost nothing.

use crate::ir::{Ex, MethodKind};
use proc_macro2::{Literal, TokenStream};
use quote::{format_ident, quote, quote_spanned};
use std::collections::HashMap;
use syn::{BinOp, Ident};

/// A node of the graph, by index; children always have smaller indices than their parents.
pub type Id = usize;

#[derive(Clone, PartialEq, Eq, Hash)]
enum Op {
    /// A variable the outputs are differentiated by (a state, input or parameter), by slot.
    Var(usize),
    /// A value with no derivative (data, the sample time, a named constant), by index into `leaves`.
    Leaf(usize),
    /// A literal, by its bits.
    Num(u64),
    Neg(Id),
    Add(Id, Id),
    Sub(Id, Id),
    Mul(Id, Id),
    Div(Id, Id),
    /// A function of the model language; constant arguments (of `powf`, `log`) are leaf nodes.
    Call(String, Vec<Id>),
    Powi(Id, i32),
}

/// An expression graph with common subexpressions shared.
#[derive(Clone)]
pub struct Graph {
    nodes: Vec<Op>,
    index: HashMap<Op, Id>,
    leaves: Vec<TokenStream>,
    leaf_index: HashMap<String, Id>,
    /// Memoised derivatives: (node, slot) -> derivative node, `None` for a structural zero.
    derivatives: HashMap<(Id, usize), Option<Id>>,
}

impl Graph {
    pub fn new() -> Self {
        Graph {
            nodes: Vec::new(),
            index: HashMap::new(),
            leaves: Vec::new(),
            leaf_index: HashMap::new(),
            derivatives: HashMap::new(),
        }
    }

    fn intern(&mut self, op: Op) -> Id {
        if let Some(&id) = self.index.get(&op) {
            return id;
        }
        self.nodes.push(op.clone());
        self.index.insert(op, self.nodes.len() - 1);
        self.nodes.len() - 1
    }

    pub fn var(&mut self, slot: usize) -> Id {
        self.intern(Op::Var(slot))
    }

    /// A value without derivative, emitted as `tokens` (equal tokens are one leaf).
    pub fn leaf(&mut self, tokens: TokenStream) -> Id {
        let key = tokens.to_string();
        if let Some(&id) = self.leaf_index.get(&key) {
            return id;
        }
        self.leaves.push(tokens);
        let id = self.intern(Op::Leaf(self.leaves.len() - 1));
        self.leaf_index.insert(key, id);
        id
    }

    pub fn num(&mut self, v: f64) -> Id {
        self.intern(Op::Num(v.to_bits()))
    }

    fn value(&self, id: Id) -> Option<f64> {
        match self.nodes[id] {
            Op::Num(bits) => Some(f64::from_bits(bits)),
            _ => None,
        }
    }

    // The constructors fold literals (IEEE arithmetic is the same at compile time as at run time)
    // and drop additions of zero and multiplications by one. They also drop multiplications by
    // zero, which differs from run time only where the other factor is infinite or NaN, and the
    // filter rejects such a step anyway.

    pub fn neg(&mut self, a: Id) -> Id {
        match &self.nodes[a] {
            Op::Num(bits) => self.num(-f64::from_bits(*bits)),
            Op::Neg(inner) => *inner,
            _ => self.intern(Op::Neg(a)),
        }
    }

    pub fn add(&mut self, a: Id, b: Id) -> Id {
        match (self.value(a), self.value(b)) {
            (Some(x), Some(y)) => self.num(x + y),
            (Some(0.0), _) => b,
            (_, Some(0.0)) => a,
            _ => self.intern(Op::Add(a, b)),
        }
    }

    pub fn sub(&mut self, a: Id, b: Id) -> Id {
        match (self.value(a), self.value(b)) {
            (Some(x), Some(y)) => self.num(x - y),
            (Some(0.0), _) => self.neg(b),
            (_, Some(0.0)) => a,
            _ => self.intern(Op::Sub(a, b)),
        }
    }

    pub fn mul(&mut self, a: Id, b: Id) -> Id {
        match (self.value(a), self.value(b)) {
            (Some(x), Some(y)) => self.num(x * y),
            (Some(0.0), _) | (_, Some(0.0)) => self.num(0.0),
            (Some(1.0), _) => b,
            (_, Some(1.0)) => a,
            (Some(-1.0), _) => self.neg(b),
            (_, Some(-1.0)) => self.neg(a),
            _ => self.intern(Op::Mul(a, b)),
        }
    }

    pub fn div(&mut self, a: Id, b: Id) -> Id {
        match (self.value(a), self.value(b)) {
            (Some(x), Some(y)) => self.num(x / y),
            (Some(0.0), _) => self.num(0.0),
            (_, Some(1.0)) => a,
            _ => self.intern(Op::Div(a, b)),
        }
    }

    pub fn call(&mut self, f: &str, args: Vec<Id>) -> Id {
        self.intern(Op::Call(f.to_string(), args))
    }

    pub fn powi(&mut self, a: Id, n: i32) -> Id {
        match n {
            1 => a,
            _ => self.intern(Op::Powi(a, n)),
        }
    }

    /// Lowers a body expression; `env` gives the node of every name in scope.
    pub fn lower(&mut self, ex: &Ex, env: &HashMap<String, Id>) -> Id {
        match ex {
            Ex::Var(v) => env[&v.to_string()],
            Ex::Const(p) => self.leaf(const_leaf(p)),
            Ex::Float(f) => self.num(f.base10_parse::<f64>().expect("a float literal")),
            Ex::Int(_) => unreachable!("checked: an integer is only `powi`'s exponent"),
            Ex::Neg(e) => {
                let e = self.lower(e, env);
                self.neg(e)
            }
            Ex::Paren(e) => self.lower(e, env),
            Ex::Binary(l, op, r) => {
                let (l, r) = (self.lower(l, env), self.lower(r, env));
                match op {
                    BinOp::Add(_) => self.add(l, r),
                    BinOp::Sub(_) => self.sub(l, r),
                    BinOp::Mul(_) => self.mul(l, r),
                    _ => self.div(l, r),
                }
            }
            Ex::Method { receiver, method, kind, args } => {
                let a = self.lower(receiver, env);
                match kind {
                    MethodKind::Int => {
                        let Ex::Int(n) = &args[0] else { unreachable!("checked: an integer literal") };
                        self.powi(a, n.base10_parse::<i32>().expect("checked: fits i32"))
                    }
                    _ => {
                        let mut all = vec![a];
                        all.extend(args.iter().map(|e| self.lower(e, env)));
                        self.call(&method.to_string(), all)
                    }
                }
            }
        }
    }

    /// d node / d slot, `None` where it is structurally zero.
    pub fn derivative(&mut self, id: Id, slot: usize) -> Option<Id> {
        if let Some(&d) = self.derivatives.get(&(id, slot)) {
            return d;
        }
        let d = self.derive(id, slot);
        self.derivatives.insert((id, slot), d);
        d
    }

    fn derive(&mut self, id: Id, slot: usize) -> Option<Id> {
        let op = self.nodes[id].clone();
        match op {
            Op::Var(s) => (s == slot).then(|| self.num(1.0)),
            Op::Leaf(_) | Op::Num(_) => None,
            Op::Neg(a) => {
                let da = self.derivative(a, slot)?;
                Some(self.neg(da))
            }
            Op::Add(a, b) => {
                let (da, db) = (self.derivative(a, slot), self.derivative(b, slot));
                self.sum(da, db)
            }
            Op::Sub(a, b) => {
                let (da, db) = (self.derivative(a, slot), self.derivative(b, slot));
                self.difference(da, db)
            }
            Op::Mul(a, b) => {
                let da = self.derivative(a, slot).map(|da| self.mul(da, b));
                let db = self.derivative(b, slot).map(|db| self.mul(a, db));
                self.sum(da, db)
            }
            Op::Div(a, b) => {
                // (a / b)' = (a' - (a / b) b') / b
                let da = self.derivative(a, slot);
                let db = self.derivative(b, slot).map(|db| self.mul(id, db));
                let top = self.difference(da, db)?;
                Some(self.div(top, b))
            }
            Op::Powi(a, n) => {
                let da = self.derivative(a, slot)?;
                if n == 0 {
                    return None;
                }
                let lower = if n == 1 { self.num(1.0) } else { self.powi(a, n - 1) };
                let n = self.num(f64::from(n));
                let scale = self.mul(n, lower);
                Some(self.mul(scale, da))
            }
            Op::Call(f, args) => self.derive_call(id, &f, &args, slot),
        }
    }

    /// a + b of two derivatives, `None` standing for a structural zero.
    fn sum(&mut self, a: Option<Id>, b: Option<Id>) -> Option<Id> {
        match (a, b) {
            (Some(a), Some(b)) => Some(self.add(a, b)),
            (a, b) => a.or(b),
        }
    }

    /// a - b of two derivatives, `None` standing for a structural zero.
    fn difference(&mut self, a: Option<Id>, b: Option<Id>) -> Option<Id> {
        match (a, b) {
            (a, None) => a,
            (None, Some(b)) => Some(self.neg(b)),
            (Some(a), Some(b)) => Some(self.sub(a, b)),
        }
    }

    /// The chain rule for one function of the model language; `id` is the call itself.
    fn derive_call(&mut self, id: Id, f: &str, args: &[Id], slot: usize) -> Option<Id> {
        let a = args[0];
        if f == "atan2" {
            // atan2(y, x)' = (x y' - y x') / (x^2 + y^2), defined wherever (x, y) != (0, 0).
            let (y, x) = (a, args[1]);
            let dy = self.derivative(y, slot).map(|dy| self.mul(x, dy));
            let dx = self.derivative(x, slot).map(|dx| self.mul(y, dx));
            let top = self.difference(dy, dx)?;
            let (xx, yy) = (self.mul(x, x), self.mul(y, y));
            let r2 = self.add(xx, yy);
            return Some(self.div(top, r2));
        }
        if f == "powd" {
            // (a^b)' = a^b (b' ln a + b a' / a)
            let b = args[1];
            let db = self.derivative(b, slot).map(|db| {
                let ln = self.call("ln", vec![a]);
                self.mul(db, ln)
            });
            let da = self.derivative(a, slot).map(|da| {
                let ba = self.div(b, a);
                self.mul(ba, da)
            });
            let inner = self.sum(db, da)?;
            return Some(self.mul(id, inner));
        }
        if f == "mul_add" {
            // (a b + c)' = a' b + a b' + c'
            let (b, c) = (args[1], args[2]);
            let da = self.derivative(a, slot).map(|da| self.mul(da, b));
            let db = self.derivative(b, slot).map(|db| self.mul(a, db));
            let dc = self.derivative(c, slot);
            let ab = self.sum(da, db);
            return self.sum(ab, dc);
        }
        let da = self.derivative(a, slot)?;
        let one = self.num(1.0);
        // The derivative of f at a, as a node: f'(a), multiplied by a' below.
        let scale = match f {
            "sin" => self.call("cos", vec![a]),
            "cos" => {
                let s = self.call("sin", vec![a]);
                self.neg(s)
            }
            "tan" => {
                let t2 = self.mul(id, id);
                self.add(one, t2)
            }
            "asin" | "acos" => {
                let a2 = self.mul(a, a);
                let rest = self.sub(one, a2);
                let root = self.call("sqrt", vec![rest]);
                let inv = self.div(one, root);
                if f == "asin" { inv } else { self.neg(inv) }
            }
            "atan" => {
                let a2 = self.mul(a, a);
                let den = self.add(one, a2);
                self.div(one, den)
            }
            "sinh" => self.call("cosh", vec![a]),
            "cosh" => self.call("sinh", vec![a]),
            "tanh" => {
                let t2 = self.mul(id, id);
                self.sub(one, t2)
            }
            "asinh" | "acosh" => {
                let a2 = self.mul(a, a);
                let rest = if f == "asinh" { self.add(a2, one) } else { self.sub(a2, one) };
                let root = self.call("sqrt", vec![rest]);
                self.div(one, root)
            }
            "atanh" => {
                let a2 = self.mul(a, a);
                let den = self.sub(one, a2);
                self.div(one, den)
            }
            "sqrt" => {
                let half = self.num(0.5);
                self.div(half, id)
            }
            "cbrt" => {
                let c2 = self.mul(id, id);
                let three = self.num(3.0);
                let den = self.mul(three, c2);
                self.div(one, den)
            }
            "exp" => id,
            "exp2" => {
                let ln2 = self.num(std::f64::consts::LN_2);
                self.mul(id, ln2)
            }
            "exp_m1" => self.add(id, one),
            "ln" => self.div(one, a),
            "log2" | "log10" => {
                let ln_base = self.num(if f == "log2" { std::f64::consts::LN_2 } else { std::f64::consts::LN_10 });
                let den = self.mul(a, ln_base);
                self.div(one, den)
            }
            "log" => {
                let ln_base = self.call("ln", vec![args[1]]);
                let den = self.mul(a, ln_base);
                self.div(one, den)
            }
            "ln_1p" => {
                let den = self.add(one, a);
                self.div(one, den)
            }
            "recip" => {
                let r2 = self.mul(id, id);
                self.neg(r2)
            }
            "abs" => self.call("signum", vec![a]),
            "signum" => return None,
            "powf" => {
                let c = args[1];
                let c1 = self.sub(c, one);
                let lower = self.call("powf", vec![a, c1]);
                self.mul(c, lower)
            }
            other => unreachable!("no derivative rule for `{other}`"),
        };
        Some(self.mul(scale, da))
    }

    /// Which nodes depend on a variable whose slot `dual` marks: in code generic over the scalar
    /// (`__D`, dual numbers of a batch fit's unknowns), these are `__D` and the others stay `f64`.
    pub fn duals(&self, dual: &dyn Fn(usize) -> bool) -> Vec<bool> {
        let mut duals: Vec<bool> = Vec::with_capacity(self.nodes.len());
        for (id, op) in self.nodes.iter().enumerate() {
            let d = match op {
                Op::Var(slot) => dual(*slot),
                _ => self.children(id).iter().any(|&c| duals[c]),
            };
            duals.push(d);
        }
        duals
    }

    /// Straight-line code for the nodes `outputs` need that are not `available` already, in
    /// dependency order: `let __sN: f64 = ...;` (see [`node_name`]), variables bound by
    /// `var(slot)`. A `sin` and a `cos` of one argument are computed together. With `duals`
    /// ([`Graph::duals`]) the marked nodes are `__D`, computed by num-dual's `DualNum`, and mix with
    /// the `f64` ones as dual-by-`f64` operations. Returns the code and what is available after it.
    pub fn emit(
        &self,
        outputs: &[Id],
        available: &[bool],
        rt: &TokenStream,
        var: &dyn Fn(usize) -> TokenStream,
        duals: Option<&[bool]>,
    ) -> (TokenStream, Vec<bool>) {
        let mut available = available.to_vec();
        available.resize(self.nodes.len(), false);
        let mut needed = vec![false; self.nodes.len()];
        let mut stack: Vec<Id> = outputs.to_vec();
        while let Some(id) = stack.pop() {
            if available[id] || std::mem::replace(&mut needed[id], true) {
                continue;
            }
            stack.extend(self.children(id));
        }
        // sin and cos of one argument, both needed: computed by one sin_cos.
        let mut pairs: HashMap<Id, (Option<Id>, Option<Id>)> = HashMap::new();
        for (id, op) in self.nodes.iter().enumerate() {
            if let (true, Op::Call(f, args)) = (needed[id], op)
                && (f == "sin" || f == "cos")
            {
                let entry = pairs.entry(args[0]).or_default();
                if f == "sin" { entry.0 = Some(id) } else { entry.1 = Some(id) }
            }
        }
        let mut code = TokenStream::new();
        for (id, op) in self.nodes.iter().enumerate().filter(|(id, _)| needed[*id]) {
            let name = node_name(id);
            let n = node_name;
            if let Some(duals) = duals.filter(|d| d[id]) {
                if let Some(line) = self.emit_dual(id, op, duals, &pairs, rt, var) {
                    code.extend(line);
                }
                continue;
            }
            let line = match op {
                Op::Var(slot) => {
                    let e = var(*slot);
                    quote!(let #name: f64 = #e;)
                }
                Op::Leaf(_) | Op::Num(_) => {
                    let e = self.atom(id);
                    quote!(let #name: f64 = #e;)
                }
                Op::Neg(a) => {
                    let a = n(*a);
                    quote!(let #name: f64 = -#a;)
                }
                Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => {
                    let (a, b) = (n(*a), n(*b));
                    let op = match op {
                        Op::Add(..) => quote!(+),
                        Op::Sub(..) => quote!(-),
                        Op::Mul(..) => quote!(*),
                        _ => quote!(/),
                    };
                    quote!(let #name: f64 = #a #op #b;)
                }
                Op::Powi(a, k) => {
                    let a = n(*a);
                    quote!(let #name: f64 = #rt::math::powi(#a, #k);)
                }
                Op::Call(f, args) if (f == "sin" || f == "cos") && matches!(pairs[&args[0]], (Some(_), Some(_))) => {
                    // Emitted once, at the first of the pair.
                    let (Some(s), Some(c)) = pairs[&args[0]] else { unreachable!("matched") };
                    if id != s.min(c) {
                        continue;
                    }
                    let (s, c, a) = (n(s), n(c), n(args[0]));
                    quote!(let (#s, #c): (f64, f64) = #rt::math::sin_cos(#a);)
                }
                Op::Call(f, args) => {
                    let f = format_ident!("{}", f);
                    let args = args.iter().map(|&a| n(a));
                    quote!(let #name: f64 = #rt::math::#f(#(#args),*);)
                }
            };
            code.extend(line);
        }
        for (a, n) in available.iter_mut().zip(needed) {
            *a |= n;
        }
        (code, available)
    }

    /// One dual node's `let` (`None` for the second of a `sin_cos` pair): the operand that is
    /// `f64` goes on the right of `+` and `*`, and is lifted where num-dual takes no `f64`.
    fn emit_dual(
        &self,
        id: Id,
        op: &Op,
        duals: &[bool],
        pairs: &HashMap<Id, (Option<Id>, Option<Id>)>,
        rt: &TokenStream,
        var: &dyn Fn(usize) -> TokenStream,
    ) -> Option<TokenStream> {
        let name = node_name(id);
        let n = node_name;
        let lift = |a: Id| {
            let v = n(a);
            if duals[a] { quote!(#v) } else { quote!(<__D as ::core::convert::From<f64>>::from(#v)) }
        };
        let e = match op {
            Op::Var(slot) => var(*slot),
            Op::Neg(a) => {
                let a = n(*a);
                quote!(-#a)
            }
            Op::Add(a, b) | Op::Mul(a, b) => {
                let op = if matches!(op, Op::Add(..)) { quote!(+) } else { quote!(*) };
                let (a, b) = if duals[*a] { (*a, *b) } else { (*b, *a) };
                let (a, b) = (n(a), n(b));
                quote!(#a #op #b)
            }
            Op::Sub(a, b) | Op::Div(a, b) => {
                let op = if matches!(op, Op::Sub(..)) { quote!(-) } else { quote!(/) };
                let (a, b) = (lift(*a), n(*b));
                quote!(#a #op #b)
            }
            Op::Powi(a, k) => {
                let a = n(*a);
                quote!(#rt::DualNum::powi(&#a, #k))
            }
            Op::Call(f, args) if (f == "sin" || f == "cos") && matches!(pairs[&args[0]], (Some(_), Some(_))) => {
                let (Some(s), Some(c)) = pairs[&args[0]] else { unreachable!("matched") };
                if id != s.min(c) {
                    return None;
                }
                let (s, c, a) = (n(s), n(c), n(args[0]));
                return Some(quote!(let (#s, #c): (__D, __D) = #rt::DualNum::sin_cos(&#a);));
            }
            Op::Call(f, args) => {
                let method = format_ident!("{}", f);
                let a = args.first().map(|&a| lift(a));
                match f.as_str() {
                    "atan2" => {
                        let b = lift(args[1]);
                        quote!(#rt::atan2(#a, #b))
                    }
                    "tanh" => quote!(#rt::tanh(#a)),
                    "abs" | "signum" => quote!(#rt::Signed::#method(&#a)),
                    // A constant exponent or base stays `f64`, as `DualNum` takes it.
                    "powf" | "log" if !duals[args[1]] => {
                        let c = n(args[1]);
                        quote!(#rt::DualNum::#method(&#a, #c))
                    }
                    "powf" => {
                        let c = n(args[1]);
                        quote!(#rt::DualNum::powd(&#a, #c))
                    }
                    "log" => {
                        let base = n(args[1]);
                        quote!((#rt::DualNum::ln(&#a) / #rt::DualNum::ln(&#base)))
                    }
                    _ => {
                        let rest = args[1..].iter().map(|&a| lift(a));
                        quote!(#rt::DualNum::#method(&#a #(, #rest)*))
                    }
                }
            }
            Op::Leaf(_) | Op::Num(_) => unreachable!("constants are never dual"),
        };
        Some(quote!(let #name: __D = #e;))
    }

    fn atom(&self, id: Id) -> TokenStream {
        match &self.nodes[id] {
            Op::Var(_) => unreachable!("bound by `emit`'s caller"),
            Op::Leaf(k) => self.leaves[*k].clone(),
            Op::Num(bits) => {
                let v = f64::from_bits(*bits);
                if v.is_finite() {
                    let lit = Literal::f64_unsuffixed(v);
                    quote!(#lit)
                } else if v.is_nan() {
                    quote!(f64::NAN)
                } else if v > 0.0 {
                    quote!(f64::INFINITY)
                } else {
                    quote!(f64::NEG_INFINITY)
                }
            }
            _ => unreachable!("not an atom"),
        }
    }

    fn children(&self, id: Id) -> Vec<Id> {
        match &self.nodes[id] {
            Op::Var(_) | Op::Leaf(_) | Op::Num(_) => vec![],
            Op::Neg(a) | Op::Powi(a, _) => vec![*a],
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => vec![*a, *b],
            Op::Call(_, args) => args.clone(),
        }
    }

    /// Whether `id` is the variable of `slot` itself (a state the process leaves unchanged).
    pub fn is_var(&self, id: Id, slot: usize) -> bool {
        self.nodes[id] == Op::Var(slot)
    }

    /// Whether `id` is the literal zero.
    pub fn is_zero(&self, id: Id) -> bool {
        self.value(id) == Some(0.0)
    }
}

#[cfg(test)]
impl Graph {
    /// The value of a node in `f64`, variables by slot and leaves by `leaf`: what the emitted code
    /// computes, for the tests.
    pub fn evaluate(&self, id: Id, x: &[f64], leaf: &dyn Fn(&TokenStream) -> f64) -> f64 {
        let e = |id: &Id| self.evaluate(*id, x, leaf);
        match &self.nodes[id] {
            Op::Var(s) => x[*s],
            Op::Leaf(k) => leaf(&self.leaves[*k]),
            Op::Num(bits) => f64::from_bits(*bits),
            Op::Neg(a) => -e(a),
            Op::Add(a, b) => e(a) + e(b),
            Op::Sub(a, b) => e(a) - e(b),
            Op::Mul(a, b) => e(a) * e(b),
            Op::Div(a, b) => e(a) / e(b),
            Op::Powi(a, n) => e(a).powi(*n),
            Op::Call(f, args) => crate::test_support::apply(f, &args.iter().map(e).collect::<Vec<_>>()),
        }
    }
}

/// A named constant as a leaf: a block that reads it as an `f64`, spanned at the path.
pub fn const_leaf(p: &syn::Path) -> TokenStream {
    let span = syn::spanned::Spanned::span(p);
    quote_spanned!(span=> { let __c: f64 = #p; __c })
}

pub fn node_name(id: Id) -> Ident {
    format_ident!("__s{}", id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::apply;
    use quote::ToTokens;

    /// A test expression, evaluated directly in f64: the independent side of the checks.
    #[derive(Clone, Debug)]
    enum T {
        Var(usize),
        Num(f64),
        Neg(Box<T>),
        Bin(char, Box<T>, Box<T>),
        Powi(Box<T>, i32),
        /// A function; for `powf` and `log` the second argument is a constant, as `lower` makes it.
        Call(&'static str, Vec<T>),
    }

    const UNARY: [&str; 22] = [
        "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "sqrt", "cbrt",
        "exp", "exp2", "exp_m1", "ln", "log2", "log10", "ln_1p", "recip",
    ];

    fn direct(t: &T, x: &[f64]) -> f64 {
        match t {
            T::Var(s) => x[*s],
            T::Num(v) => *v,
            T::Neg(a) => -direct(a, x),
            T::Bin(op, a, b) => {
                let (a, b) = (direct(a, x), direct(b, x));
                match op {
                    '+' => a + b,
                    '-' => a - b,
                    '*' => a * b,
                    _ => a / b,
                }
            }
            T::Powi(a, n) => direct(a, x).powi(*n),
            T::Call(f, args) => apply(f, &args.iter().map(|a| direct(a, x)).collect::<Vec<_>>()),
        }
    }

    fn build(g: &mut Graph, t: &T) -> Id {
        match t {
            T::Var(s) => g.var(*s),
            T::Num(v) => g.num(*v),
            T::Neg(a) => {
                let a = build(g, a);
                g.neg(a)
            }
            T::Bin(op, a, b) => {
                let (a, b) = (build(g, a), build(g, b));
                match op {
                    '+' => g.add(a, b),
                    '-' => g.sub(a, b),
                    '*' => g.mul(a, b),
                    _ => g.div(a, b),
                }
            }
            T::Powi(a, n) => {
                let a = build(g, a);
                g.powi(a, *n)
            }
            T::Call(f, args) if *f == "powf" || *f == "log" => {
                let a = build(g, &args[0]);
                let T::Num(c) = args[1] else { panic!("a constant") };
                let c = g.leaf(Literal::f64_unsuffixed(c).into_token_stream());
                g.call(f, vec![a, c])
            }
            T::Call(f, args) => {
                let ids = args.iter().map(|a| build(g, a)).collect();
                g.call(f, ids)
            }
        }
    }

    fn eval(g: &Graph, id: Id, x: &[f64]) -> f64 {
        g.evaluate(id, x, &|leaf| leaf.to_string().parse().expect("a literal leaf"))
    }

    struct Lcg(u64);

    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn below(&mut self, n: usize) -> usize {
            (self.next() * n as f64) as usize % n
        }
    }

    /// A random expression over three variables, its functions' arguments kept inside their
    /// domains (1.5 + t^2 where a function needs a positive argument, 0.9 sin t for asin).
    fn random(rng: &mut Lcg, depth: usize) -> T {
        let b = |t: T| Box::new(t);
        let positive = |t: T| T::Bin('+', b(T::Num(1.5)), b(T::Bin('*', b(t.clone()), b(t))));
        if depth == 0 || rng.next() < 0.2 {
            return match rng.below(6) {
                0 => T::Num([0.0, 1.0, 2.5, -0.5][rng.below(4)]),
                _ => T::Var(rng.below(3)),
            };
        }
        match rng.below(10) {
            0 => T::Neg(b(random(rng, depth - 1))),
            1..=3 => {
                let op = ['+', '-', '*', '/'][rng.below(4)];
                let (l, r) = (random(rng, depth - 1), random(rng, depth - 1));
                if op == '/' { T::Bin(op, b(l), b(positive(r))) } else { T::Bin(op, b(l), b(r)) }
            }
            4 => T::Powi(b(random(rng, depth - 1)), [0, 1, 2, 3, -1][rng.below(5)]),
            5 => T::Call("atan2", vec![random(rng, depth - 1), positive(random(rng, depth - 1))]),
            6 => T::Call("mul_add", vec![random(rng, depth - 1), random(rng, depth - 1), random(rng, depth - 1)]),
            7 => {
                let (l, r) = (random(rng, depth - 1), random(rng, depth - 1));
                match rng.below(4) {
                    0 => T::Call("powd", vec![positive(l), T::Call("sin", vec![r])]),
                    1 => T::Call("powf", vec![positive(l), T::Num(1.7)]),
                    2 => T::Call("log", vec![positive(l), T::Num(3.0)]),
                    _ => T::Call(["abs", "signum"][rng.below(2)], vec![T::Bin('+', b(T::Num(0.3)), b(l))]),
                }
            }
            _ => {
                let f = UNARY[rng.below(UNARY.len())];
                let a = random(rng, depth - 1);
                let a = match f {
                    "asin" | "acos" | "atanh" => T::Bin('*', b(T::Num(0.9)), b(T::Call("sin", vec![a]))),
                    "sqrt" | "ln" | "log2" | "log10" | "ln_1p" | "recip" | "cbrt" => positive(a),
                    "acosh" => T::Bin('+', b(T::Num(1.0)), b(positive(a))),
                    "exp" | "exp2" | "exp_m1" | "sinh" | "cosh" | "tan" => T::Call("sin", vec![a]),
                    _ => a,
                };
                T::Call(f, vec![a])
            }
        }
    }

    /// Runs the straight-line code `emit` produced: `let` statements of f64 arithmetic, calls of
    /// `rt::math::f(..)`, the `sin_cos` pair, and the variables bound as `x0`, `x1`, ...
    fn run_emitted(code: TokenStream, x: &[f64]) -> HashMap<String, f64> {
        fn value(e: &syn::Expr, locals: &HashMap<String, f64>, x: &[f64]) -> f64 {
            match e {
                syn::Expr::Lit(l) => match &l.lit {
                    syn::Lit::Float(f) => f.base10_parse().expect("a float"),
                    syn::Lit::Int(i) => i.base10_parse().expect("an integer"),
                    _ => panic!("a number"),
                },
                syn::Expr::Path(p) => {
                    let name = p.path.segments.last().expect("a name").ident.to_string();
                    match name.strip_prefix('x') {
                        Some(slot) if p.path.segments.len() == 1 => x[slot.parse::<usize>().expect("a slot")],
                        _ => match name.as_str() {
                            "NAN" => f64::NAN,
                            "INFINITY" => f64::INFINITY,
                            "NEG_INFINITY" => f64::NEG_INFINITY,
                            _ => locals[&name],
                        },
                    }
                }
                syn::Expr::Unary(u) => -value(&u.expr, locals, x),
                // The generic code's `&a` receivers, as `DualNum`'s methods take them.
                syn::Expr::Reference(r) => value(&r.expr, locals, x),
                syn::Expr::Paren(p) => value(&p.expr, locals, x),
                syn::Expr::Binary(b) => {
                    let (l, r) = (value(&b.left, locals, x), value(&b.right, locals, x));
                    match b.op {
                        syn::BinOp::Add(_) => l + r,
                        syn::BinOp::Sub(_) => l - r,
                        syn::BinOp::Mul(_) => l * r,
                        _ => l / r,
                    }
                }
                syn::Expr::Call(c) => {
                    let syn::Expr::Path(f) = c.func.as_ref() else { panic!("a function") };
                    let f = f.path.segments.last().expect("a name").ident.to_string();
                    let args: Vec<f64> = c.args.iter().map(|a| value(a, locals, x)).collect();
                    // `<__D as From<f64>>::from`: at f64, the value itself.
                    if f == "from" { args[0] } else { apply(&f, &args) }
                }
                other => panic!("not straight-line code: {}", other.to_token_stream()),
            }
        }
        let block: syn::Block = syn::parse2(quote!({ #code })).expect("statements");
        let mut locals = HashMap::new();
        for stmt in block.stmts {
            let syn::Stmt::Local(local) = stmt else { panic!("only lets") };
            let init = &local.init.expect("initialised").expr;
            let syn::Pat::Type(typed) = &local.pat else { panic!("typed") };
            match typed.pat.as_ref() {
                syn::Pat::Ident(name) => {
                    let v = value(init, &locals, x);
                    locals.insert(name.ident.to_string(), v);
                }
                syn::Pat::Tuple(pair) => {
                    let syn::Expr::Call(c) = init.as_ref() else { panic!("sin_cos") };
                    let a = value(&c.args[0], &locals, x);
                    for (p, v) in pair.elems.iter().zip([a.sin(), a.cos()]) {
                        let syn::Pat::Ident(name) = p else { panic!("a name") };
                        locals.insert(name.ident.to_string(), v);
                    }
                }
                _ => panic!("a let of a name or a pair"),
            }
        }
        locals
    }

    /// Emits 1500 random expressions and their derivatives in two passes that share what the
    /// first made available (as the generated Jacobian code does after the values), runs the code
    /// and checks every node against the graph; with `dual`, the code generic over the scalar, and
    /// each `let`'s type. Returns the nodes checked and the `f64` and `__D` lets typed.
    fn check_emission(seed: u64, dual: Option<&dyn Fn(usize) -> bool>) -> (usize, [usize; 2]) {
        let mut rng = Lcg(seed);
        let rt = quote!(rt);
        let var = |slot: usize| {
            let x = format_ident!("x{}", slot);
            quote!(#x)
        };
        let (mut checked, mut typed) = (0, [0, 0]);
        for _ in 0..1500 {
            let (t, u) = (random(&mut rng, 4), random(&mut rng, 3));
            let mut g = Graph::new();
            let (a, b) = (build(&mut g, &t), build(&mut g, &u));
            let da: Vec<Id> = (0..3).filter_map(|s| g.derivative(a, s)).collect();
            let duals = dual.map(|dual| g.duals(dual));
            let x: Vec<f64> = (0..3).map(|_| rng.next() * 2.0 - 1.0).collect();
            let leaf = |l: &TokenStream| l.to_string().parse::<f64>().expect("a literal");
            let (first, available) = g.emit(&[a], &[], &rt, &var, duals.as_deref());
            let rest: Vec<Id> = [b].iter().chain(&da).copied().collect();
            let (second, _) = g.emit(&rest, &available, &rt, &var, duals.as_deref());
            let locals = run_emitted(quote!(#first #second), &x);
            for id in [a, b].into_iter().chain(da) {
                let (want, got) = (g.evaluate(id, &x, &leaf), locals[&node_name(id).to_string()]);
                if want.is_finite() {
                    assert!(want == got || (want - got).abs() <= 1e-15 * want.abs(), "{t:?}: {got} vs {want}");
                    checked += 1;
                }
            }
            // The second pass recomputes nothing the first made available.
            assert!(
                !second.to_string().contains(&format!("let {} ", node_name(a))),
                "{t:?}: the first output recomputed"
            );
            let text = quote!(#first #second).to_string();
            for (id, &d) in duals.iter().flatten().enumerate() {
                let name = node_name(id);
                let (f64_let, dual_let) = (format!("let {name} : f64 ="), format!("let {name} : __D ="));
                if text.contains(&f64_let) || text.contains(&dual_let) {
                    assert_eq!(text.contains(&dual_let), d, "{t:?}: node {id}'s type");
                    typed[usize::from(d)] += 1;
                }
            }
        }
        (checked, typed)
    }

    /// The `f64` code computes every requested node as the graph does.
    #[test]
    fn emitted_code_computes_the_graph() {
        let (checked, _) = check_emission(29, None);
        assert!(checked > 3000, "only {checked} nodes checked");
    }

    /// The code generic over the scalar computes every node as the graph does (run at `f64`, as
    /// the interpreter reads `__D`), and types as `__D` exactly the nodes that depend on a dual
    /// slot: slot 1 stands for an input, which stays `f64`, and what reads only it and literals
    /// is computed in `f64`.
    #[test]
    fn generic_code_computes_the_graph_and_types_what_depends_on_the_duals() {
        let (checked, typed) = check_emission(31, Some(&|slot| slot != 1));
        assert!(checked > 3000, "only {checked} nodes checked");
        assert!(typed[0] > 1000 && typed[1] > 1000, "types checked: {typed:?}");
    }

    /// What the `f64` interpreter above cannot tell apart, in the generic code's text: atan2 and
    /// tanh go to the runtime's own (num-dual's are NaN at x = 0 and beyond |x| = 710), abs and
    /// signum to `Signed`, a constant exponent or base stays `f64` (a dual one is `powd`, or a
    /// quotient of logarithms), and a sine and cosine of one dual argument are one `sin_cos`,
    /// emitted before anything reads either.
    #[test]
    fn generic_code_calls_the_dual_safe_functions() {
        let mut g = Graph::new();
        let (x, input, y) = (g.var(0), g.var(1), g.var(2));
        let sin = g.call("sin", vec![x]);
        let reads_sin = g.mul(sin, input);
        let cos = g.call("cos", vec![x]);
        let (c, base) = (g.leaf(quote!(1.7)), g.leaf(quote!(3.0)));
        let outputs = [
            reads_sin,
            cos,
            g.call("atan2", vec![x, input]),
            g.call("tanh", vec![x]),
            g.call("abs", vec![x]),
            g.call("signum", vec![y]),
            g.call("powf", vec![x, c]),
            g.call("powf", vec![x, y]),
            g.call("log", vec![x, base]),
            g.call("log", vec![x, y]),
        ];
        let duals = g.duals(&|slot| slot != 1);
        let (code, _) = g.emit(
            &outputs,
            &[],
            &quote!(rt),
            &|slot| {
                let v = format_ident!("x{}", slot);
                quote!(#v)
            },
            Some(&duals),
        );
        let text = code.to_string();
        let (n, lifted) = (
            |id: Id| node_name(id).to_string(),
            |id: Id| format!("< __D as :: core :: convert :: From < f64 >> :: from ({})", node_name(id)),
        );
        let has = |want: String| assert!(text.contains(&want), "no `{want}` in {text}");
        has(format!("rt :: atan2 ({} , {})", n(x), lifted(input)));
        has(format!("rt :: tanh ({})", n(x)));
        has(format!("rt :: Signed :: abs (& {})", n(x)));
        has(format!("rt :: Signed :: signum (& {})", n(y)));
        has(format!("rt :: DualNum :: powf (& {} , {})", n(x), n(c)));
        has(format!("rt :: DualNum :: powd (& {} , {})", n(x), n(y)));
        has(format!("rt :: DualNum :: log (& {} , {})", n(x), n(base)));
        has(format!("(rt :: DualNum :: ln (& {}) / rt :: DualNum :: ln (& {}))", n(x), n(y)));
        assert_eq!(text.matches("sin_cos").count(), 1, "{text}");
        assert!(!text.contains("DualNum :: sin (") && !text.contains("DualNum :: cos ("), "{text}");
        let pair = text.find("sin_cos").expect("the pair");
        let reader = text.find(&format!("let {} :", n(reads_sin))).expect("its reader");
        assert!(pair < reader, "the pair after its reader: {text}");
        // The literals and the input's reads are f64, as is nothing that reads a dual.
        has(format!("let {} : f64 = 1.7 ;", n(c)));
        has(format!("let {} : __D = {} * {} ;", n(reads_sin), n(sin), n(input)));
    }

    /// Non-finite literals (a folded 1 / 0) are emitted as the constants they are.
    #[test]
    fn non_finite_literals_are_emitted_as_themselves() {
        let mut g = Graph::new();
        let ids = [g.num(f64::INFINITY), g.num(f64::NEG_INFINITY), g.num(f64::NAN), g.num(-0.25)];
        let (code, _) = g.emit(&ids, &[], &quote!(rt), &|_| unreachable!("no variables"), None);
        let locals = run_emitted(code, &[]);
        let got: Vec<f64> = ids.iter().map(|id| locals[&node_name(*id).to_string()]).collect();
        assert_eq!((got[0], got[1], got[3]), (f64::INFINITY, f64::NEG_INFINITY, -0.25));
        assert!(got[2].is_nan());
    }

    /// The graph's values equal the direct evaluation (the constructors' folding keeps the
    /// value), and every derivative equals central differences of the direct evaluation, with
    /// structural zeros only where the derivative is zero.
    #[test]
    fn derivatives_equal_central_differences_on_random_expressions() {
        let mut rng = Lcg(17);
        let mut checked = 0;
        for _ in 0..3000 {
            let t = random(&mut rng, 4);
            let mut g = Graph::new();
            let id = build(&mut g, &t);
            let x: Vec<f64> = (0..3).map(|_| rng.next() * 2.0 - 1.0).collect();
            let v = direct(&t, &x);
            // Skip points where any subexpression is not finite (a 1 / 0 that atan2 hides).
            if !v.is_finite() || v.abs() > 1e6 || (0..g.nodes.len()).any(|n| !eval(&g, n, &x).is_finite()) {
                continue;
            }
            let got = eval(&g, id, &x);
            assert!((got - v).abs() <= 1e-12 * (1.0 + v.abs()), "{t:?}: {got} vs {v}");
            for slot in 0..3 {
                let at = |h: f64| {
                    let mut y = x.clone();
                    y[slot] += h;
                    direct(&t, &y)
                };
                let fd = |h: f64| (at(h) - at(-h)) / (2.0 * h);
                let (coarse, fine) = (fd(1e-4), fd(1e-5));
                // Skip where the difference quotient itself is unsettled (a kink of abs or
                // signum nearby, or a steep function).
                if !fine.is_finite() || (coarse - fine).abs() > 1e-6 * (1.0 + fine.abs()) {
                    continue;
                }
                let d = g.derivative(id, slot).map_or(0.0, |d| eval(&g, d, &x));
                assert!((d - fine).abs() <= 1e-5 * (1.0 + fine.abs()), "{t:?} d/dx{slot}: {d} vs {fine}");
                checked += 1;
            }
        }
        assert!(checked > 5000, "only {checked} derivatives checked");
    }

    /// Literals fold and the neutral elements drop out, so a derivative with no dependence is a
    /// structural zero, not a node.
    #[test]
    fn constructors_fold_literals_and_drop_neutral_elements() {
        let mut g = Graph::new();
        let (x, two, three, zero, one) = (g.var(0), g.num(2.0), g.num(3.0), g.num(0.0), g.num(1.0));
        let five = g.add(two, three);
        assert_eq!(g.value(five), Some(5.0));
        let m = g.sub(two, three);
        assert_eq!(g.value(m), Some(-1.0));
        let six = g.mul(two, three);
        assert_eq!(g.value(six), Some(6.0));
        let q = g.div(three, two);
        assert_eq!(g.value(q), Some(1.5));
        let kept = [g.add(zero, x), g.add(x, zero), g.sub(x, zero), g.mul(one, x), g.mul(x, one), g.div(x, one)];
        assert_eq!(kept, [x; 6]);
        assert_eq!(g.powi(x, 1), x);
        let (zx, xz) = (g.mul(zero, x), g.mul(x, zero));
        assert!(g.is_zero(zx) && g.is_zero(xz));
        let nx = g.neg(x);
        assert_eq!(g.neg(nx), x);
        assert_eq!(g.sub(zero, x), nx);
        let minus_two = g.neg(two);
        assert_eq!(g.value(minus_two), Some(-2.0));
        // Equal subexpressions are one node.
        let s1 = g.call("sin", vec![x]);
        assert_eq!(g.call("sin", vec![x]), s1);
        let y = g.var(1);
        assert!(g.derivative(s1, 1).is_none() && g.derivative(y, 0).is_none());
        assert!(g.is_var(x, 0) && !g.is_var(x, 1) && !g.is_var(s1, 0));
        let p0 = g.powi(x, 0);
        assert!(g.derivative(p0, 0).is_none());
        let sign = g.call("signum", vec![x]);
        assert!(g.derivative(sign, 0).is_none());
        // A factor of -1 is a negation, and zero divided is zero.
        let minus_one = g.num(-1.0);
        assert_eq!((g.mul(minus_one, x), g.mul(x, minus_one)), (nx, nx));
        let zero_over = g.div(zero, x);
        assert!(g.is_zero(zero_over) && !g.is_zero(x) && !g.is_zero(one));
    }
}
