//! What the workspace's manifest promises of the build, checked against
//! the lock file cargo resolved.

/// The lock file's entries for `name`: each `[[package]]` block.
fn packages(name: &str) -> Vec<String> {
    let lock = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.lock")).unwrap();
    lock.split("[[package]]")
        .filter(|block| block.lines().any(|l| l.trim() == format!("name = \"{name}\"")))
        .map(str::to_string)
        .collect()
}

/// The empty bindgen of patches/bindgen stands in for the one iceoryx2's
/// platform layer lists (docs/build-profile.md, "Three more cuts"). Should
/// iceoryx2 move to another bindgen version, cargo would only warn that the
/// patch is unused and compile the real one, clang-sys and regex with it,
/// again: this fails instead.
#[test]
fn the_empty_bindgen_stands_in_for_iceoryx2s() {
    let bindgen = packages("bindgen");
    assert_eq!(bindgen.len(), 1, "{bindgen:?}");
    assert!(
        !bindgen[0].contains("source ="),
        "bindgen comes from a registry, not patches/bindgen: update the patch's version\n{}",
        bindgen[0]
    );
    assert!(packages("clang-sys").is_empty(), "clang-sys is in the build again");
}
