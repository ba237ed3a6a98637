//! The dashboard drawn from a [`Model`]: a pure function of the model and
//! the viewer's choices, so that a `TestBackend` renders what a terminal
//! shows.
//!
//! At 80×24 every panel fits with its figures; a larger terminal widens
//! the charts and lengthens the event log.

use super::model::{ilc_name, LoopState, Model, Point};
use super::threads::LoopThread;
use crate::wire::telemetry::{Percentiles, StatusMsg};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph};
use ratatui::Frame;

/// The figures panel's width: its longest line (the percentile table) and
/// a border.
const FIGURES_WIDTH: u16 = 40;

/// What the viewer chose.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub instance: String,
    /// The charts' time window, in periods (1..=[`super::model::MAX_WINDOW_PERIODS`]).
    pub periods: u32,
    pub paused: bool,
}

/// Draw the whole dashboard.
pub fn render(frame: &mut Frame, model: &Model, view: &View) {
    let area = frame.area();
    let log_height = (area.height / 5).max(4);
    let [header, body, log, help] = Layout::vertical([
        Constraint::Length(2),
        Constraint::Min(8),
        Constraint::Length(log_height),
        Constraint::Length(1),
    ])
    .areas(area);
    frame.render_widget(header_lines(model, view), header);
    let [charts, figures] = Layout::horizontal([
        Constraint::Min(20),
        Constraint::Length(FIGURES_WIDTH.min(area.width / 2)),
    ])
    .areas(body);
    let [lambda, voltage, errors] = Layout::vertical([
        Constraint::Percentage(44),
        Constraint::Percentage(28),
        Constraint::Percentage(28),
    ])
    .areas(charts);

    let points: Vec<Point> = model.window(view.periods).copied().collect();
    // Two braille dots a column: more points than that cannot show.
    let width = usize::from(charts.width) * 2;
    let span = time_span(&points);
    let l1 = series(&points, width, |p| p.lambda1);
    let ld = series(&points, width, |p| p.lambda_d);
    let mut title = vec![Span::styled("λ1", Style::new().cyan())];
    if !ld.is_empty() {
        title.extend([Span::raw(" "), Span::styled("λ1d", Style::new().yellow())]);
    }
    title.push(Span::raw(format!("  {span}")));
    let (x, y) = bounds(&points, &[&l1, &ld]);
    let sets = vec![line(&l1, Color::Cyan), line(&ld, Color::Yellow)];
    frame.render_widget(chart(title, sets, x, y, linear(y)), lambda);

    let v = series(&points, width, |p| p.voltage);
    let (x, y) = bounds(&points, &[&v]);
    let title = vec![Span::styled("voltage", Style::new().magenta())];
    frame.render_widget(chart(title, vec![line(&v, Color::Magenta)], x, y, linear(y)), voltage);

    match model.status.as_ref() {
        Some(s) => {
            let e = period_errors(s);
            let bound = bound_line(s, &e);
            let (x, y) = log_bounds(&e, &bound);
            let title = error_title(s, &e);
            let sets = vec![line(&bound, Color::Red), line(&e, Color::Green)];
            frame.render_widget(chart(title, sets, x, y, powers(y)), errors);
        }
        None => frame.render_widget(Paragraph::new("").block(titled("max |e| per period")), errors),
    }
    frame.render_widget(figures_panel(model), figures);
    frame.render_widget(event_log(model, usize::from(log.height.saturating_sub(1))), log);
    frame.render_widget(help_line(model, view), help);
}

/// A block with its title on a top border only, to spare rows.
fn titled<'a>(title: impl Into<Line<'a>>) -> Block<'a> {
    Block::new().borders(Borders::TOP).title(title)
}

/// The state line and the scene line.
fn header_lines<'a>(model: &Model, view: &View) -> Paragraph<'a> {
    let (state, color) = match model.state() {
        LoopState::Waiting => (format!("waiting for a loop on {}", view.instance), Color::Yellow),
        LoopState::Attached => (
            format!("attached to {}, waiting for its first message", view.instance),
            Color::Yellow,
        ),
        LoopState::Running => ("running".to_string(), Color::Green),
        LoopState::Silent(secs) => (format!("silent for {secs} s (the plant stalled or died)"), Color::Red),
        LoopState::Ended(text) if text.is_empty() => ("ended".to_string(), Color::Cyan),
        LoopState::Ended(text) => (format!("ended: {text}"), Color::Cyan),
        LoopState::Gone => (
            "the loop is gone (no publisher, no last message)".to_string(),
            Color::Red,
        ),
    };
    let mut first = Vec::new();
    // The waiting lines name the instance themselves.
    if model.status.is_some() {
        first.push(Span::styled(
            format!("{} ", view.instance),
            Style::new().add_modifier(Modifier::BOLD),
        ));
    }
    first.push(Span::styled(state, Style::new().fg(color).add_modifier(Modifier::BOLD)));
    if let (Some(t), Some(s)) = (model.t, model.status.as_ref()) {
        first.push(Span::raw(format!("  t {t:.2} of {}", s.duration)));
    }
    if view.paused {
        first.push(Span::styled(
            " PAUSED ",
            Style::new().fg(Color::Black).bg(Color::Yellow),
        ));
    }
    let scene = model.status.as_ref().map_or(String::new(), |s| s.scene().to_string());
    Paragraph::new(vec![Line::from(first), Line::from(scene)])
}

/// At most about `width` of the points' values (every k-th), NaNs left out.
fn series(points: &[Point], width: usize, value: impl Fn(&Point) -> f64) -> Vec<(f64, f64)> {
    let step = points.len().div_ceil(width.max(1)).max(1);
    points
        .iter()
        .step_by(step)
        .map(|p| (p.t, value(p)))
        .filter(|(_, v)| v.is_finite())
        .collect()
}

/// The x bounds of `points`, and y bounds around every series' values.
fn bounds(points: &[Point], series: &[&[(f64, f64)]]) -> ([f64; 2], [f64; 2]) {
    let x = match (points.first(), points.last()) {
        (Some(a), Some(b)) if b.t > a.t => [a.t, b.t],
        (Some(a), _) => [a.t, a.t + 1.0],
        _ => [0.0, 1.0],
    };
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.iter().map(|p| p.1))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let y = if lo.is_finite() && hi > lo {
        let pad = 0.05 * (hi - lo);
        [lo - pad, hi + pad]
    } else if lo.is_finite() {
        [lo - 0.5, lo + 0.5]
    } else {
        [0.0, 1.0]
    };
    (x, y)
}

fn time_span(points: &[Point]) -> String {
    match (points.first(), points.last()) {
        (Some(a), Some(b)) => format!("t {:.2}–{:.2}", a.t, b.t),
        _ => String::new(),
    }
}

fn line(data: &[(f64, f64)], color: Color) -> Dataset<'_> {
    Dataset::default()
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::new().fg(color))
        .data(data)
}

/// A chart with y labels at its bounds and no x axis: the title says the
/// span, which keeps the rows for the curve.
fn chart<'a>(title: Vec<Span<'a>>, sets: Vec<Dataset<'a>>, x: [f64; 2], y: [f64; 2], labels: [String; 2]) -> Chart<'a> {
    Chart::new(sets)
        .block(titled(Line::from(title)))
        .x_axis(Axis::default().bounds(x))
        .y_axis(Axis::default().bounds(y).labels(labels).style(Style::new().dark_gray()))
        .legend_position(None)
}

/// The bounds of a linear axis as labels, to 3 decimals.
fn linear(y: [f64; 2]) -> [String; 2] {
    [format!("{:.3}", y[0]), format!("{:.3}", y[1])]
}

/// The bounds of a log10 axis as powers of ten.
fn powers(y: [f64; 2]) -> [String; 2] {
    [format!("1e{}", y[0] as i32), format!("1e{}", y[1] as i32)]
}

/// `(k, log10 max |e|)` of the periods the status carries, where positive.
fn period_errors(s: &StatusMsg) -> Vec<(f64, f64)> {
    s.periods()
        .filter(|(_, e)| e.is_finite() && *e > 0.0)
        .map(|(k, e)| (k as f64, e.log10()))
        .collect()
}

/// The bound across the periods shown, in log10 (none open loop).
fn bound_line(s: &StatusMsg, e: &[(f64, f64)]) -> Vec<(f64, f64)> {
    match (e.first(), e.last()) {
        (Some(a), Some(b)) if s.bound.is_finite() && s.bound > 0.0 => {
            vec![(a.0, s.bound.log10()), (b.0.max(a.0 + 1.0), s.bound.log10())]
        }
        _ => Vec::new(),
    }
}

/// Whole decades around the errors and the bound.
fn log_bounds(e: &[(f64, f64)], bound: &[(f64, f64)]) -> ([f64; 2], [f64; 2]) {
    let x = match (e.first(), e.last()) {
        (Some(a), Some(b)) => [a.0, b.0.max(a.0 + 1.0)],
        _ => [0.0, 1.0],
    };
    let (lo, hi) = e
        .iter()
        .chain(bound)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
    let y = if lo.is_finite() {
        [lo.floor(), hi.ceil().max(lo.floor() + 1.0)]
    } else {
        [-3.0, 0.0]
    };
    (x, y)
}

/// Which periods, and the bound (the figures panel has the last value).
fn error_title<'a>(s: &StatusMsg, e: &[(f64, f64)]) -> Vec<Span<'a>> {
    let (Some(first), Some(last)) = (e.first(), e.last()) else {
        let why = if s.bound.is_nan() { "open loop" } else { "none yet" };
        return vec![Span::raw(format!("max |e| per period: {why}"))];
    };
    let mut title = vec![
        Span::styled("max|e|", Style::new().green()),
        Span::raw(format!(" periods {}–{} (log)", first.0, last.0)),
    ];
    if s.bound.is_finite() {
        title.push(Span::styled(" vs bound", Style::new().red()));
    }
    title
}

/// The open period's max error so far, and the bound it is judged against.
fn last_period(s: &StatusMsg) -> [String; 2] {
    let last = match s.periods().last().filter(|(_, e)| e.is_finite()) {
        Some((k, e)) => format!("max|e| period {k}: {e:.2e}"),
        None => "max|e|: none yet".to_string(),
    };
    let bound = match s.bound {
        b if b.is_finite() => format!("bound (A)        {b:.2e}"),
        _ => "bound: none, open loop".to_string(),
    };
    [last, bound]
}

/// Nanoseconds as µs in 7 columns, a space first: one decimal below
/// 1 ms, whole µs above (up to a second).
fn us(ns: u64) -> String {
    let us = ns as f64 / 1000.0;
    if us < 999.95 {
        format!(" {us:>6.1}")
    } else {
        format!(" {us:>6.0}")
    }
}

fn percentiles_row(label: &str, p: &Percentiles) -> String {
    format!("{label:<10}{}{}{}{}", us(p.p50), us(p.p99), us(p.p999), us(p.max))
}

/// The loop's counters, latencies, CPU, losses and learning.
fn figures_panel<'a>(model: &Model) -> Paragraph<'a> {
    let block = Block::new().borders(Borders::TOP | Borders::LEFT).title("figures");
    let Some(s) = model.status.as_ref() else {
        return Paragraph::new("no status yet").block(block);
    };
    let [last, bound] = last_period(s);
    let lines = vec![
        format!("ticks {}  at {:.0}/s", s.ticks, s.tick_hz),
        format!("served fresh {} late {} planned {}", s.fresh, s.late, s.planned),
        format!("       held {} safe {}", s.held, s.safe),
        format!(
            "cmds on time {} late {} missing {}",
            s.on_time_commands, s.late_commands, s.missing_commands
        ),
        format!("dropped readings {}  behind {}", s.dropped_readings, s.behind),
        format!("faults {}  restarts {}", s.faults, s.restarts),
        format!("CPU {:.1} %", 100.0 * s.cpu_share),
        format!(
            "lost {} msgs here, {} records plant",
            model.messages_lost, s.records_dropped
        ),
        format!("ILC {}  K_ILC {:.3}", ilc_name(s.ilc), s.k_ilc),
        last,
        bound,
        format!("{:<10}{:>7}{:>7}{:>7}{:>7}", "µs", "p50", "p99", "p99.9", "max"),
        percentiles_row("lateness", &s.lateness_ns),
        percentiles_row("round trip", &s.round_trip_ns),
    ];
    let lines = lines
        .into_iter()
        .chain(model.loop_threads.iter().flat_map(loop_thread_rows));
    Paragraph::new(lines.into_iter().map(Line::from).collect::<Vec<_>>()).block(block)
}

/// A daemon's loop thread in two rows: `plant fifo 80 cpu 1 locked 214M`,
/// then its page faults and preemptions so far.
fn loop_thread_rows(t: &LoopThread) -> [String; 2] {
    let policy = match t.policy {
        "other" => "normal".to_string(),
        p => format!("{p} {}", t.priority),
    };
    [
        format!(
            "{:<5} {policy} cpu {} locked {}M",
            if t.daemon == "controller" { "ctrl" } else { t.daemon },
            t.cpus,
            t.locked_kib / 1024
        ),
        format!(
            "      faults {} ({} major) preempted {}",
            t.minor_faults + t.major_faults,
            t.major_faults,
            t.involuntary_switches
        ),
    ]
}

/// The last `rows` events, newest last.
fn event_log<'a>(model: &Model, rows: usize) -> Paragraph<'a> {
    let n = model.events().len();
    let lines: Vec<Line> = model
        .events()
        .skip(n.saturating_sub(rows))
        .map(|e| {
            let color = match e.kind {
                super::model::LogKind::FaultStart => Color::Red,
                super::model::LogKind::FaultEnd => Color::Green,
                _ => Color::Cyan,
            };
            Line::from(vec![
                Span::raw(format!("t {:>9.3} ", e.t)),
                Span::styled(format!("{:<9} ", e.kind.label()), Style::new().fg(color)),
                Span::raw(e.text.clone()),
            ])
        })
        .collect();
    Paragraph::new(lines).block(titled(format!("events ({n})")))
}

fn help_line<'a>(model: &Model, view: &View) -> Line<'a> {
    let window = match model.status.as_ref().map(|s| s.period) {
        Some(p) if p.is_finite() && p > 0.0 => format!(" ({:.1} t0)", p * f64::from(view.periods)),
        _ => String::new(),
    };
    Line::from(vec![
        Span::styled("q", Style::new().bold()),
        Span::raw(" quit  "),
        Span::styled("p", Style::new().bold()),
        Span::raw(if view.paused { " resume  " } else { " pause  " }),
        Span::styled("+/-", Style::new().bold()),
        Span::raw(format!(" window {} periods{window}", view.periods)),
    ])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::monitor::model::tests::msg;
    use crate::wire::telemetry::*;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    /// The screen `model` makes at `width`×`height`, one string a row.
    pub fn screen(model: &Model, view: &View, width: u16, height: u16) -> Vec<String> {
        let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
        terminal.draw(|f| render(f, model, view)).unwrap();
        let buffer = terminal.backend().buffer();
        (0..height)
            .map(|y| (0..width).map(|x| buffer[(x, y)].symbol()).collect::<String>())
            .collect()
    }

    fn view(paused: bool) -> View {
        View {
            instance: "rig-1".into(),
            periods: 3,
            paused,
        }
    }

    /// A closed-loop run with known figures, its fault, then its end.
    fn closed_loop() -> Model {
        let mut m = Model::default();
        m.set_plant(Some(true));
        for b in 0..10u64 {
            let mut x = msg(77, b, b * 64, 64);
            for r in x.records.iter_mut() {
                r.lambda_d = 1.6;
            }
            let s = &mut x.status;
            s.ticks = 4321;
            s.tick_hz = 1000.0;
            s.duration = 200.0;
            s.late_commands = 17;
            s.missing_commands = 3;
            s.on_time_commands = 4301;
            s.lateness_ns = Percentiles {
                p50: 12_300,
                p99: 45_600,
                p999: 78_900,
                max: 123_400,
            };
            s.round_trip_ns = Percentiles {
                p50: 2_100,
                p99: 3_200,
                p999: 5_488_600,
                max: 29_786_100,
            };
            s.cpu_share = 0.125;
            s.ilc = ILC_RAMPING;
            s.k_ilc = 0.75;
            s.bound = 0.05;
            s.periods_len = 3;
            s.first_period = 4;
            s.period_max_error[..3].copy_from_slice(&[0.2, 0.02, 0.002]);
            if b == 4 {
                x.push_event(EventMsg::new(
                    EVENT_FAULT_START,
                    26.0,
                    None,
                    "sensor-dropout: holding λ1",
                ));
            }
            if b != 6 {
                m.apply(&x);
            }
        }
        let thread = |daemon, policy, priority, cpus: &str| LoopThread {
            daemon,
            pid: 7,
            policy,
            priority,
            cpus: cpus.into(),
            locked_kib: 220_000,
            minor_faults: 140,
            major_faults: 2,
            involuntary_switches: 3,
        };
        m.loop_threads = vec![
            thread("plant", "fifo", 80, "1"),
            thread("controller", "other", 0, "0-1"),
        ];
        m
    }

    fn assert_shows(screen: &[String], what: &str) {
        assert!(
            screen.iter().any(|l| l.contains(what)),
            "`{what}` is not on the screen:\n{}",
            screen.join("\n")
        );
    }

    #[test]
    fn the_figures_sent_are_the_figures_shown_at_80x24_and_larger() {
        let m = closed_loop();
        for (w, h) in [(80, 24), (160, 48)] {
            let s = screen(&m, &view(false), w, h);
            assert_shows(&s, "rig-1 running");
            assert_shows(&s, "ilc-pd G=5 Kp=2 Kd=8 lockstep 0 Hz wait=hybrid driver=model");
            assert_shows(&s, "ticks 4321  at 1000/s");
            assert_shows(&s, "cmds on time 4301 late 17 missing 3");
            assert_shows(&s, "lateness     12.3   45.6   78.9  123.4");
            // Above a millisecond in whole µs, the columns still apart.
            assert_shows(&s, "round trip    2.1    3.2   5489  29786");
            assert_shows(&s, "CPU 12.5 %");
            if h >= 48 {
                assert_shows(&s, "plant fifo 80 cpu 1 locked 214M");
                assert_shows(&s, "ctrl  normal cpu 0-1 locked 214M");
                assert_shows(&s, "      faults 142 (2 major) preempted 3");
            }
            assert_shows(&s, "lost 1 msgs here, 0 records plant");
            assert_shows(&s, "ILC ramping  K_ILC 0.750");
            assert_shows(&s, "t    26.000 fault     sensor-dropout: holding λ1");
            assert_shows(&s, "λ1 λ1d");
            assert_shows(&s, "periods 4–6");
            assert_shows(&s, "max|e| periods 4–6 (log) vs bound");
            assert_shows(&s, "max|e| period 6: 2.00e-3");
            assert_shows(&s, "bound (A)        5.00e-2");
            // Decades around the errors (2e-3..0.2) and the bound.
            assert_shows(&s, "1e-3");
            assert_shows(&s, "1e0");
            assert_shows(&s, "window 3 periods (30.0 t0)");
            assert!(!s.iter().any(|l| l.contains("PAUSED")));
        }
        // The larger screen has the room: a longer log, wider charts.
        let small = screen(&m, &view(false), 80, 24);
        let large = screen(&m, &view(false), 160, 48);
        let dots = |s: &[String]| {
            s.iter()
                .flat_map(|l| l.chars())
                .filter(|c| ('\u{2801}'..='\u{28ff}').contains(c))
                .count()
        };
        assert!(
            dots(&large) > 2 * dots(&small),
            "{} against {}",
            dots(&large),
            dots(&small)
        );
    }

    #[test]
    fn the_end_a_pause_and_an_open_loop_are_said() {
        let mut m = closed_loop();
        let mut last = msg(77, 10, 640, 1);
        last.flags = TELEMETRY_ENDED;
        last.push_event(EventMsg::new(EVENT_RUN_END, 64.0, None, "the duration was reached"));
        m.apply(&last);
        m.set_plant(Some(false));
        let s = screen(&m, &view(true), 80, 24);
        assert_shows(&s, "rig-1 ended: the duration was reached");
        assert_shows(&s, "PAUSED");
        assert_shows(&s, "run end   the duration was reached");
        assert_shows(&s, "p resume");

        let mut open = Model::default();
        open.set_plant(Some(true));
        open.apply(&msg(5, 0, 0, 64));
        let s = screen(&open, &view(false), 80, 24);
        assert_shows(&s, "max |e| per period: open loop");
        assert_shows(&s, "bound: none, open loop");
        assert!(!s.iter().any(|l| l.contains("λ1d")), "{}", s.join("\n"));
        open.set_silence(std::time::Duration::from_secs(4));
        assert_shows(&screen(&open, &view(false), 80, 24), "silent for 4 s");
        open.set_plant(Some(false));
        assert_shows(&screen(&open, &view(false), 80, 24), "the loop is gone");
        assert_shows(
            &screen(&Model::default(), &view(false), 80, 24),
            "waiting for a loop on rig-1",
        );
    }
}
