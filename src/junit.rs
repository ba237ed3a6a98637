//! `--junit FILE`: a run's expectations as a JUnit XML report, the format
//! GitLab, Jenkins and GitHub Actions read. One test suite named after the
//! scene; one test case per key of its `[expect]` (a failure when the run
//! missed it, an error when it was not evaluated), and one, `run`, that is
//! an error unless the run itself ended cleanly (exit 0, or 6 for a missed
//! bound, and no error: not stopped by a signal, no controller lost on the
//! way), so that a report never passes on a run that failed; the run's log
//! tail in `system-err`.

use crate::output::expectations::Expectation;
use std::fmt::Write as _;
use std::path::Path;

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
/// the run printed) as its `system-err`.
pub fn report(name: &str, ran: &Ran, log: &[String]) -> String {
    let ended = ended(ran.error, ran.code);
    let clean = ran.error.is_none() && matches!(ran.code, crate::exit::OK | crate::exit::EXPECTATION);
    let time = ran.wall_seconds;
    let mut cases = vec![Case::run(&ended, clean)];
    cases.extend(ran.expectations.iter().map(|e| Case::of(e, &ended)));
    let failures = cases
        .iter()
        .filter(|c| matches!(c.outcome, Outcome::Failure(_)))
        .count();
    let errors = cases.iter().filter(|c| matches!(c.outcome, Outcome::Error(_))).count();
    let name = escape(name);
    let mut xml = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        xml,
        "<testsuites name=\"balloon\" tests=\"{}\" failures=\"{failures}\" errors=\"{errors}\" time=\"{time}\">",
        cases.len()
    );
    let _ = writeln!(
        xml,
        "  <testsuite name=\"{name}\" tests=\"{}\" failures=\"{failures}\" errors=\"{errors}\" time=\"{time}\">",
        cases.len()
    );
    for case in &cases {
        let _ = write!(
            xml,
            "    <testcase classname=\"{name}\" name=\"{}\" time=\"0\"",
            escape(&case.key)
        );
        match &case.outcome {
            Outcome::Passed => xml.push_str("/>\n"),
            Outcome::Failure(message) => {
                let m = escape(message);
                let _ = writeln!(
                    xml,
                    ">\n      <failure type=\"expectation\" message=\"{m}\">{m}</failure>\n    </testcase>"
                );
            }
            Outcome::Error(message) => {
                let m = escape(message);
                let _ = writeln!(
                    xml,
                    ">\n      <error type=\"run\" message=\"{m}\">{m}</error>\n    </testcase>"
                );
            }
        }
    }
    let _ = writeln!(xml, "    <system-err>{}</system-err>", escape(&log.join("\n")));
    xml.push_str("  </testsuite>\n</testsuites>\n");
    xml
}

/// The scene's name in the report: its file's stem, or `builtin`.
pub fn scene_name(scene: Option<&Path>) -> String {
    scene
        .and_then(|p| p.file_stem())
        .map_or("builtin".to_string(), |s| s.to_string_lossy().into_owned())
}

struct Case {
    key: String,
    outcome: Outcome,
}

enum Outcome {
    Passed,
    Failure(String),
    Error(String),
}

impl Case {
    /// The case of `e`, in a run that `ended` so.
    fn of(e: &Expectation, ended: &str) -> Self {
        let outcome = match e.met {
            Some(true) => Outcome::Passed,
            Some(false) => Outcome::Failure(e.line()),
            None => Outcome::Error(format!("{} ({ended})", e.line())),
        };
        Self {
            key: e.key.clone(),
            outcome,
        }
    }

    /// The run's own case: passed if it ended `clean`ly.
    fn run(ended: &str, clean: bool) -> Self {
        let outcome = if clean {
            Outcome::Passed
        } else {
            Outcome::Error(ended.to_string())
        };
        Self {
            key: "run".into(),
            outcome,
        }
    }
}

/// How the run ended (it exited with `code`), for a message.
fn ended(error: Option<&str>, code: u8) -> String {
    match error {
        Some(e) => format!("exit {code}: {e}"),
        None => format!("exit {code}"),
    }
}

/// `text` as XML character data or an attribute value: the five special
/// characters escaped, a terminal's colour codes (a daemon's log) dropped,
/// and the other control characters XML 1.0 does not allow with them.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\u{1b}' => {
                // ESC [ parameters intermediates final, the final byte in
                // @..~ (ECMA-48's control sequence): a colour or style.
                if chars.peek() == Some(&'[') {
                    chars.next();
                    for d in chars.by_ref() {
                        if ('@'..='~').contains(&d) {
                            break;
                        }
                    }
                }
            }
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{fffe}' || c == '\u{ffff}' => {}
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn special_and_control_characters_are_escaped_or_dropped() {
        assert_eq!(
            escape("a<b & \"c\" 'd'>"),
            "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;"
        );
        assert_eq!(escape("\u{1b}[2mlog\u{1b}[0m\n\u{7}"), "log\n");
        // Sequences that end in a byte other than a letter end there too.
        assert_eq!(escape("\u{1b}[2~a\u{1b}[1@b\u{1b}[?25lc\u{ffff}"), "abc");
    }
}
