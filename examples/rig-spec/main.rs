//! A lab's integration test of its own scene, as its `cargo test` would
//! hold it: `examples/rig-spec/rig.toml` states the spec in `[expect]`, and
//! the test runs the scene both ways (in this process, and as the two
//! daemons) and asserts it with `balloon::testing`. A missed bound fails
//! the test with a line per bound (`steady_max_error_pct: 0.06, expected ≤
//! 0.05: MISSED`).
//!
//! `cargo test --release --example rig_spec` (the repository's test command
//! runs it too).

fn main() {
    eprintln!("this example is a test: cargo test --release --example rig_spec");
}

#[cfg(test)]
mod tests {
    use balloon::testing::Scenario;

    const SCENE: &str = "examples/rig-spec/rig.toml";

    #[test]
    fn the_rig_tracks_to_spec_in_one_process() {
        let run = Scenario::new(SCENE).simulate().unwrap();
        run.assert_expectations();
    }

    #[test]
    fn the_rig_tracks_to_spec_as_two_daemons() {
        let run = Scenario::new(SCENE).launch().unwrap();
        run.assert_expectations();
        // Anything else the summary holds, typed.
        assert_eq!(
            run.summary.daemons.as_ref().and_then(|d| d.controller_exit_code),
            Some(0)
        );
    }

    #[test]
    #[should_panic(expected = "steady_max_error_pct")]
    fn a_spec_the_rig_cannot_meet_fails_naming_the_bound() {
        Scenario::new(SCENE)
            .set("expect.steady_max_error_pct=0.001")
            .simulate()
            .unwrap()
            .assert_expectations();
    }
}
