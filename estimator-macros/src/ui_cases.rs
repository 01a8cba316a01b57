//! The trybuild cases of `tests/tests/ui`, run in process through `parse` and `check`: each
//! case's first error must be the macro's, with the message and the line and column of its
//! `.stderr`. The trybuild suite checks the same through rustc; this runs in milliseconds, so that
//! the macro's own tests see every mistake a user can make (and mutation testing can use them).

use crate::test_support::model_bodies;
use proc_macro2::TokenStream;
use std::path::Path;

/// The first error of the macro on `body`, as (message, line, 1-based column).
fn first_error(body: TokenStream) -> Option<(String, usize, usize)> {
    let err = match syn::parse2::<crate::ast::ModelDecl>(body) {
        Ok(decl) => crate::check::check(decl).err()?,
        Err(err) => err,
    };
    let start = err.span().start();
    Some((err.into_iter().next()?.to_string(), start.line, start.column + 1))
}

#[test]
fn every_trybuild_case_fails_in_check_with_its_message_at_its_token() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/tests/ui");
    let mut cases = 0;
    for category in std::fs::read_dir(&root).expect("the ui folder") {
        for entry in std::fs::read_dir(category.expect("entry").path()).expect("a category") {
            let path = entry.expect("entry").path();
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let source = std::fs::read_to_string(&path).expect("readable");
            let stderr = std::fs::read_to_string(path.with_extension("stderr")).expect("its .stderr");
            // Errors that rustc reports after the macro accepted the model (an undefined
            // constant, two models defining one name) are trybuild's alone.
            let Some(message) = stderr.strip_prefix("error: ") else { continue };
            let (message, rest) = message.split_once('\n').expect("a location");
            let location = rest.lines().next().and_then(|l| l.trim_start().strip_prefix("--> ")).expect("a location");
            let mut parts = location.rsplitn(3, ':');
            let column: usize = parts.next().and_then(|c| c.parse().ok()).expect("a column");
            let line: usize = parts.next().and_then(|l| l.parse().ok()).expect("a line");
            let tokens: TokenStream = source.parse().expect("the case tokenizes");
            let mut bodies = Vec::new();
            model_bodies(tokens, &mut bodies);
            let body = bodies.into_iter().next().expect("a model! invocation");
            let name = path.display();
            let (got, got_line, got_column) = first_error(body).unwrap_or_else(|| panic!("{name}: accepted"));
            assert_eq!(got, message, "{name}");
            assert_eq!((got_line, got_column), (line, column), "{name}: {message}");
            cases += 1;
        }
    }
    assert!(cases >= 55, "only {cases} cases");
}
