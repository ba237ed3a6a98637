//! `--junit FILE`: a run's expectations as a JUnit XML report, the format
//! GitLab, Jenkins and GitHub Actions read. One test suite named after the
//! scene; one test case per key of its `[expect]` (a failure when the run
//! missed it, an error when it was not evaluated), and one, `run`, that is
//! an error unless the run itself ended cleanly (exit 0, or 6 for a missed
//! bound, and no error: not stopped by a signal, no controller lost on the
//! way), so that a report never passes on a run that failed; the run's log
//! tail in `system-err`.
//!
//! Written with `quick-junit` (nextest's writer): the XML, its escaping and
//! the dropping of a terminal's colour codes and of the control characters
//! XML 1.0 does not allow (a daemon's log) are its, not ours.

use crate::output::expectations::Expectation;
use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};
use std::path::Path;
use std::time::Duration;

/// How a run ended, as its report tells it.
pub struct Ran<'a> {
    /// The process's exit code.
    pub code: u8,
    /// Why it failed or stopped early, if it did (also with exit 0 or 6:
    /// a signal, a controller the plant finished without).
    pub error: Option<&'a str>,
    /// Its expectations: evaluated, or each not evaluated when the run
    /// ended before it had a summary.
    pub expectations: &'a [Expectation],
    pub wall_seconds: f64,
}

/// The report of `ran`, a run of scene `name`, with `log` (the last lines
/// the run printed) as its `system-err`; an error only if the XML writer
/// fails.
pub fn report(name: &str, ran: &Ran, log: &[String]) -> Result<String, quick_junit::SerializeError> {
    let ended = ended(ran.error, ran.code);
    let clean = ran.error.is_none() && matches!(ran.code, crate::exit::OK | crate::exit::EXPECTATION);
    // A wall time that is not a duration (never for a run that has one) is
    // reported as none rather than panicking in `Duration`.
    let time = Duration::try_from_secs_f64(ran.wall_seconds).ok();
    let mut suite = TestSuite::new(name);
    suite.add_test_case(case(name, "run", run_status(&ended, clean)));
    for e in ran.expectations {
        suite.add_test_case(case(name, &e.key, expectation_status(e, &ended)));
    }
    suite.set_system_err(log.join("\n"));
    let mut report = Report::new("balloon");
    if let Some(time) = time {
        suite.set_time(time);
        report.set_time(time);
    }
    report.add_test_suite(suite);
    report.to_string()
}

/// The scene's name in the report: its file's stem, or `builtin`.
pub fn scene_name(scene: Option<&Path>) -> String {
    scene
        .and_then(|p| p.file_stem())
        .map_or("builtin".to_string(), |s| s.to_string_lossy().into_owned())
}

/// A case of the suite `suite` (its class name), at no time of its own:
/// the run's time is the suite's.
fn case(suite: &str, key: &str, status: TestCaseStatus) -> TestCase {
    let mut case = TestCase::new(key, status);
    case.set_classname(suite).set_time(Duration::ZERO);
    case
}

/// A failure or an error with `message` as both its attribute and its text.
fn non_success(kind: NonSuccessKind, ty: &str, message: &str) -> TestCaseStatus {
    let mut status = TestCaseStatus::non_success(kind);
    status.set_type(ty).set_message(message).set_description(message);
    status
}

/// The case of `e`, in a run that `ended` so: passed, a failure when the
/// run missed it, an error when it was not evaluated.
fn expectation_status(e: &Expectation, ended: &str) -> TestCaseStatus {
    match e.met {
        Some(true) => TestCaseStatus::success(),
        Some(false) => non_success(NonSuccessKind::Failure, "expectation", &e.line()),
        None => non_success(NonSuccessKind::Error, "run", &format!("{} ({ended})", e.line())),
    }
}

/// The run's own case: passed if it ended `clean`ly.
fn run_status(ended: &str, clean: bool) -> TestCaseStatus {
    if clean {
        TestCaseStatus::success()
    } else {
        non_success(NonSuccessKind::Error, "run", ended)
    }
}

/// How the run ended (it exited with `code`), for a message.
fn ended(error: Option<&str>, code: u8) -> String {
    match error {
        Some(e) => format!("exit {code}: {e}"),
        None => format!("exit {code}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn special_and_control_characters_are_escaped_or_dropped() {
        let ran = Ran {
            code: 1,
            error: Some("a<b & \"c\" 'd'>"),
            expectations: &[],
            wall_seconds: 1.5,
        };
        let log = ["\u{1b}[2mlog\u{1b}[0m\u{7}".to_string(), "next".to_string()];
        let xml = report("scene", &ran, &log).unwrap();
        assert!(xml.contains("a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;"), "{xml}");
        assert!(xml.contains("<system-err>log\nnext</system-err>"), "{xml}");
        assert!(!xml.contains('\u{1b}') && !xml.contains('\u{7}'), "{xml}");
    }
}
