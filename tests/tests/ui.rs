//! Every mistake a user can make in a model yields one clear error at the offending token.
//! One file per mistake under `ui/<category>/`; regenerate the `.stderr` files with
//! `TRYBUILD=overwrite cargo test -p integration-tests --test integration ui::` and read them before committing.

#[test]
fn model_mistakes_are_reported_at_the_offending_token() {
    let t = trybuild::TestCases::new();
    t.compile_fail("tests/ui/*/*.rs");
}
