//! The filter's `no_std` path (libm in place of the standard library's functions) cannot be
//! tested in the workspace's own build, where the other crates turn `estimator-core`'s `std` on:
//! this test builds and runs the core's unit tests without it, in a target directory of its own,
//! so that `cargo test --workspace` covers that path too (`math::no_std_tests`).

use std::process::Command;

#[test]
fn the_core_s_unit_tests_pass_without_std() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(&root)
        .env("CARGO_TARGET_DIR", root.join("target/no-std"))
        .args(["test", "-p", "estimator-core", "--no-default-features", "--lib"])
        .output()
        .expect("cargo runs");
    let text = format!("{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the no_std unit tests failed:\n{text}");
    // The libm path's own tests ran, not an empty selection.
    for test in ["libm_gives_the_standard_functions", "the_scalar_methods_are_the_functions"] {
        assert!(text.contains(&format!("math::no_std_tests::{test} ... ok")), "{test} did not run:\n{text}");
    }
}
