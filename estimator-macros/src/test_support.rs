//! What the macro's unit tests share: the model language's functions evaluated in `f64`, and the
//! `model!` invocations of the workspace's own sources.

use proc_macro2::{TokenStream, TokenTree};
use std::path::Path;

/// A function of the model language applied to evaluated arguments, by its name.
pub fn apply(f: &str, a: &[f64]) -> f64 {
    let x = a[0];
    match f {
        "sin" => x.sin(),
        "cos" => x.cos(),
        "tan" => x.tan(),
        "asin" => x.asin(),
        "acos" => x.acos(),
        "atan" => x.atan(),
        "sinh" => x.sinh(),
        "cosh" => x.cosh(),
        "tanh" => x.tanh(),
        "asinh" => x.asinh(),
        "acosh" => x.acosh(),
        "atanh" => x.atanh(),
        "sqrt" => x.sqrt(),
        "cbrt" => x.cbrt(),
        "exp" => x.exp(),
        "exp2" => x.exp2(),
        "exp_m1" => x.exp_m1(),
        "ln" => x.ln(),
        "log2" => x.log2(),
        "log10" => x.log10(),
        "ln_1p" => x.ln_1p(),
        "recip" => x.recip(),
        "abs" => x.abs(),
        "signum" => x.signum(),
        "log" => x.log(a[1]),
        "powf" | "powd" => x.powf(a[1]),
        "powi" => x.powi(a[1] as i32),
        "atan2" => x.atan2(a[1]),
        "mul_add" => x.mul_add(a[1], a[2]),
        other => panic!("no function `{other}`"),
    }
}

/// The bodies of every `model! { ... }` in a token stream, searched through nested groups.
pub fn model_bodies(tokens: TokenStream, out: &mut Vec<TokenStream>) {
    let tokens: Vec<TokenTree> = tokens.into_iter().collect();
    for (i, t) in tokens.iter().enumerate() {
        if let (TokenTree::Ident(id), Some(TokenTree::Punct(bang)), Some(TokenTree::Group(g))) =
            (t, tokens.get(i + 1), tokens.get(i + 2))
            && id == "model"
            && bang.as_char() == '!'
        {
            out.push(g.stream());
        } else if let TokenTree::Group(g) = t {
            model_bodies(g.stream(), out);
        }
    }
}

/// The `model!` bodies of every `.rs` file under `dir` (relative to the workspace root), with
/// the file each came from.
pub fn workspace_models(dir: &str) -> Vec<(String, TokenStream)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(dir);
    let mut files = vec![root];
    let mut found = Vec::new();
    while let Some(path) = files.pop() {
        if path.is_dir() {
            files.extend(std::fs::read_dir(&path).expect("a folder").map(|e| e.expect("entry").path()));
        } else if path.extension().is_some_and(|e| e == "rs") {
            let source = std::fs::read_to_string(&path).expect("readable");
            let Ok(tokens) = source.parse::<TokenStream>() else { continue };
            let mut bodies = Vec::new();
            model_bodies(tokens, &mut bodies);
            found.extend(bodies.into_iter().map(|b| (path.display().to_string(), b)));
        }
    }
    found
}
