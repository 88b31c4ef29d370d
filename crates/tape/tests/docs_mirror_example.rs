//! The autodiff chapter promises that its Rust code runs: every ```rust block in
//! `docs/01-autodiff.md` must be an excerpt of `examples/01-tape.rs` (which CI runs).

use std::path::Path;

/// The lines of each fenced block that opens with "```rust".
fn rust_blocks(markdown: &str) -> Vec<Vec<&str>> {
    let mut blocks = Vec::new();
    let mut current: Option<Vec<&str>> = None;
    for line in markdown.lines() {
        let fence = line.trim_start().starts_with("```");
        match (&mut current, fence) {
            (None, true) if line.trim() == "```rust" => current = Some(Vec::new()),
            (Some(_), true) => blocks.push(current.take().unwrap()),
            (Some(block), false) => block.push(line),
            _ => {}
        }
    }
    blocks
}

#[test]
fn every_rust_block_of_the_autodiff_chapter_is_an_excerpt_of_the_example() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let doc = std::fs::read_to_string(crate_dir.join("../../docs/01-autodiff.md")).unwrap();
    let example = std::fs::read_to_string(crate_dir.join("examples/01-tape.rs")).unwrap();
    let example: Vec<&str> = example.lines().map(str::trim).collect();
    let blocks = rust_blocks(&doc);
    assert!(!blocks.is_empty(), "the chapter has no Rust blocks");
    for block in blocks {
        let block: Vec<&str> = block.iter().map(|l| l.trim()).collect();
        assert!(
            example.windows(block.len()).any(|w| w == block.as_slice()),
            "this block of docs/01-autodiff.md is not an excerpt of examples/01-tape.rs:\n{}",
            block.join("\n")
        );
    }
}
