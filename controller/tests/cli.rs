//! The controller binary on its own: help and bad input (the two-process tests
//! are in the workspace's tests/loops/daemons.rs; this file also makes
//! `cargo test --workspace` build the binary they start).

use std::process::Command;

#[test]
fn help_and_bad_input() {
    let exe = env!("CARGO_BIN_EXE_balloon-controller");
    let help = Command::new(exe).arg("--help").output().unwrap();
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--instance"));
    let bad = Command::new(exe).args(["--set", "passive.g=0"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("passive.g"));
}
