//! docs/commands.md is the binaries' own `--help`: scripts/commands-doc
//! writes it, and this fails when the file and the built binaries differ
//! (a help text changed without the page, or the page edited by hand).

use crate::common::bins::bin;
use std::path::Path;
use std::process::Command;

#[test]
fn docs_commands_md_is_the_binaries_help() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The binaries this test run built, wherever cargo put them.
    let bin_dir = bin("balloon").parent().unwrap().to_path_buf();
    let out = Command::new("bash")
        .arg("scripts/commands-doc")
        .arg("--stdout")
        .env("BALLOON_BIN_DIR", &bin_dir)
        .current_dir(root)
        .output()
        .expect("bash runs scripts/commands-doc");
    assert!(
        out.status.success(),
        "scripts/commands-doc failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let generated = String::from_utf8(out.stdout).expect("the help is UTF-8");
    let committed = std::fs::read_to_string(root.join("docs/commands.md")).expect("docs/commands.md");
    if generated == committed {
        return;
    }
    let (g, c): (Vec<&str>, Vec<&str>) = (generated.lines().collect(), committed.lines().collect());
    let n = g.len().max(c.len());
    let (line, from_binaries, in_file) = match (0..n).find(|&i| g.get(i) != c.get(i)) {
        Some(i) => (
            i + 1,
            g.get(i).copied().unwrap_or("(end of the help)"),
            c.get(i).copied().unwrap_or("(end of the file)"),
        ),
        None => (n, "(the same lines)", "(another line ending or end of file)"),
    };
    panic!(
        "docs/commands.md differs from the binaries' --help ({}), first at line {line}:\n  \
         binaries: {from_binaries}\n  docs/commands.md: {in_file}\n\
         Run scripts/commands-doc (after cargo build --release) and commit docs/commands.md.",
        bin_dir.display()
    );
}
