//! The DAQ box's binary on its own: help and bad input (the driver's tests
//! against it are the workspace's tests/loops/modbus.rs; this file also makes
//! `cargo test --workspace` build the binary they start, which it builds
//! only for a package's integration tests).

use std::process::Command;

#[test]
fn help_and_bad_input() {
    let exe = env!("CARGO_BIN_EXE_balloon-daq");
    let help = Command::new(exe).arg("--help").output().unwrap();
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--listen"));
    let bad = Command::new(exe).args(["--set", "passive.g=0"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("passive.g = 0"));
}
