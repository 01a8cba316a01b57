//! The guide's one snippet that is not a doctest (the replay page's: it replays a recording from
//! the user crate) is the user crate's own example code, so it cannot drift from code that
//! compiles and runs.

fn normalised(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[test]
fn the_guide_s_replay_snippet_is_the_user_crate_example() {
    let readme = include_str!("../../docs/replay.md");
    let example = include_str!("../user-crate/examples/victoria_park.rs");
    let blocks: Vec<&str> =
        readme.split("```rust,ignore\n").skip(1).map(|b| b.split("```").next().unwrap_or("")).collect();
    assert_eq!(blocks.len(), 1, "one non-doctest snippet, the replay one");
    assert!(
        normalised(example).contains(&normalised(blocks[0])),
        "the replay page's snippet differs from the example:\n{}",
        blocks[0]
    );
}
