//! `balloon monitor`: a live view of a running loop from its telemetry
//! (`<instance>/telemetry`), as a terminal dashboard or, `--once`, the
//! latest status as JSON.
//!
//! - [`model`]: the state built from the messages (pure).
//! - [`view`]: the dashboard drawn from it (pure, rendered by `TestBackend` in tests).
//! - [`snapshot`]: the JSON of `--once`.
//!
//! This module holds the loops that feed them: the telemetry is drained
//! every [`DRAIN`] (the reader's buffer holds 64 messages, about 40 ms of
//! a lockstep run at full speed) and the screen redrawn every [`FRAME`],
//! whatever the tick rate.

pub mod model;
pub mod snapshot;
pub mod threads;
pub mod view;

use crate::ipc::telemetry::{AttachError, TelemetryReader};
use crate::ipc::LinkError;
use model::{Model, MAX_WINDOW_PERIODS};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use ratatui::DefaultTerminal;
use std::time::{Duration, Instant};
use view::View;

/// The redraw interval: 20 Hz.
pub const FRAME: Duration = Duration::from_millis(50);
/// How often waiting messages are taken between frames.
pub const DRAIN: Duration = Duration::from_millis(10);
/// How often a loop that is not there yet is looked for.
pub const RETRY: Duration = Duration::from_millis(250);
/// The windows `+` and `-` step through, in periods.
pub const WINDOWS: [u32; 10] = [1, 2, 3, 4, 6, 8, 12, 16, 24, MAX_WINDOW_PERIODS];
/// The window at start.
pub const DEFAULT_WINDOW: u32 = 3;

/// Why the monitor stopped other than by the viewer's `q`.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("cannot draw on the terminal")]
    Terminal(#[from] std::io::Error),
    #[error("no loop on `{instance}` within {wait:?}")]
    NoLoop { instance: String, wait: Duration },
    #[error("the loop on `{instance}` sent no telemetry within {wait:?}")]
    Silent { instance: String, wait: Duration },
}

/// Where the telemetry comes from: attaching (retried every [`RETRY`]
/// until a loop is there), then the reader.
pub struct Feed<A> {
    attach: A,
    reader: Option<TelemetryReader>,
    next_try: Instant,
    /// When the last message came (or the reader attached).
    last_message: Instant,
}

impl<A: FnMut() -> Result<TelemetryReader, AttachError>> Feed<A> {
    pub fn new(attach: A) -> Self {
        Self {
            attach,
            reader: None,
            next_try: Instant::now(),
            last_message: Instant::now(),
        }
    }

    /// Attach if it is time to try, then hand every waiting message to
    /// `model`; `true` if there was any.
    pub fn pump(&mut self, model: &mut Model, now: Instant) -> Result<bool, LinkError> {
        if self.reader.is_none() && now >= self.next_try {
            self.next_try = now + RETRY;
            match (self.attach)() {
                Ok(reader) => {
                    self.reader = Some(reader);
                    self.last_message = now;
                }
                Err(AttachError::NoLoop(_)) => {}
                Err(AttachError::Link(e)) => return Err(e),
            }
        }
        let Some(reader) = &self.reader else {
            model.set_plant(None);
            return Ok(false);
        };
        let mut any = false;
        while let Some(msg) = reader.try_recv()? {
            model.apply(&msg);
            any = true;
        }
        if any {
            self.last_message = now;
        }
        model.set_plant(Some(reader.plant_attached()));
        model.set_silence(now.saturating_duration_since(self.last_message));
        Ok(any)
    }

    pub fn attached(&self) -> bool {
        self.reader.is_some()
    }
}

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Quit,
    Pause,
    Wider,
    Narrower,
}

pub fn action(key: &KeyEvent) -> Option<Action> {
    if key.kind != KeyEventKind::Press {
        return None;
    }
    match key.code {
        KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => Some(Action::Quit),
        KeyCode::Char('q') | KeyCode::Esc => Some(Action::Quit),
        KeyCode::Char('p') | KeyCode::Char(' ') => Some(Action::Pause),
        KeyCode::Char('+') | KeyCode::Char('=') => Some(Action::Wider),
        KeyCode::Char('-') | KeyCode::Char('_') => Some(Action::Narrower),
        _ => None,
    }
}

/// The next window of [`WINDOWS`] up (`wider`) or down from `periods`.
pub fn step_window(periods: u32, wider: bool) -> u32 {
    if wider {
        WINDOWS.into_iter().find(|&w| w > periods).unwrap_or(MAX_WINDOW_PERIODS)
    } else {
        WINDOWS.into_iter().rev().find(|&w| w < periods).unwrap_or(WINDOWS[0])
    }
}

/// The terminal in raw mode on the alternate screen, restored when dropped
/// (ratatui's panic hook restores it on a panic as well).
struct Tui(DefaultTerminal);

impl Tui {
    fn start() -> std::io::Result<Self> {
        ratatui::try_init().map(Self).inspect_err(|_| ratatui::restore())
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        ratatui::restore();
    }
}

/// The dashboard of `instance` until the viewer quits or `interrupted`
/// (SIGINT, SIGTERM) says to stop.
pub fn dashboard<A>(
    instance: &str,
    feed: &mut Feed<A>,
    mut interrupted: impl FnMut() -> bool,
) -> Result<(), MonitorError>
where
    A: FnMut() -> Result<TelemetryReader, AttachError>,
{
    let mut tui = Tui::start()?;
    let mut model = Model::default();
    // What the screen shows while paused; the live model goes on.
    let mut frozen: Option<Model> = None;
    let mut view = View {
        instance: instance.to_string(),
        periods: DEFAULT_WINDOW,
        paused: false,
    };
    let mut next_frame = Instant::now();
    let mut next_look = Instant::now();
    loop {
        feed.pump(&mut model, Instant::now())?;
        if Instant::now() >= next_look {
            model.loop_threads = threads::read(instance);
            next_look = Instant::now() + threads::REFRESH;
        }
        if interrupted() {
            return Ok(());
        }
        let now = Instant::now();
        if now >= next_frame {
            tui.0
                .draw(|f| view::render(f, frozen.as_ref().unwrap_or(&model), &view))?;
            next_frame += FRAME;
            if next_frame < now {
                next_frame = now + FRAME;
            }
        }
        let timeout = DRAIN.min(next_frame.saturating_duration_since(Instant::now()));
        if !event::poll(timeout)? {
            continue;
        }
        match event::read()? {
            Event::Key(key) => {
                match action(&key) {
                    Some(Action::Quit) => return Ok(()),
                    Some(Action::Pause) => {
                        view.paused = !view.paused;
                        frozen = view.paused.then(|| model.clone());
                    }
                    Some(Action::Wider) => view.periods = step_window(view.periods, true),
                    Some(Action::Narrower) => view.periods = step_window(view.periods, false),
                    None => continue,
                }
                next_frame = Instant::now();
            }
            Event::Resize(..) => next_frame = Instant::now(),
            _ => {}
        }
    }
}

/// Attach within `wait`, take the history (a late joiner gets up to 64
/// recent messages) and what is waiting, and return the model.
pub fn once<A>(instance: &str, feed: &mut Feed<A>, wait: Duration) -> Result<Model, MonitorError>
where
    A: FnMut() -> Result<TelemetryReader, AttachError>,
{
    let deadline = Instant::now() + wait;
    let mut model = Model::default();
    loop {
        let now = Instant::now();
        // The history comes with the publisher's next message, all of it
        // at once; one more drain takes what was still on its way.
        if feed.pump(&mut model, now)? {
            std::thread::sleep(DRAIN);
            feed.pump(&mut model, Instant::now())?;
            model.loop_threads = threads::read(instance);
            return Ok(model);
        }
        if now >= deadline {
            let (instance, wait) = (instance.to_string(), wait);
            return Err(if feed.attached() {
                MonitorError::Silent { instance, wait }
            } else {
                MonitorError::NoLoop { instance, wait }
            });
        }
        std::thread::sleep(DRAIN);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(code: KeyCode, modifiers: KeyModifiers) -> KeyEvent {
        KeyEvent::new(code, modifiers)
    }

    #[test]
    fn keys_map_to_actions() {
        let none = KeyModifiers::NONE;
        assert_eq!(action(&key(KeyCode::Char('q'), none)), Some(Action::Quit));
        assert_eq!(
            action(&key(KeyCode::Char('c'), KeyModifiers::CONTROL)),
            Some(Action::Quit)
        );
        assert_eq!(action(&key(KeyCode::Char('c'), none)), None);
        assert_eq!(action(&key(KeyCode::Char('p'), none)), Some(Action::Pause));
        for (c, a) in [
            ('+', Action::Wider),
            ('=', Action::Wider),
            ('-', Action::Narrower),
            ('_', Action::Narrower),
        ] {
            assert_eq!(action(&key(KeyCode::Char(c), none)), Some(a));
        }
        let mut release = key(KeyCode::Char('q'), none);
        release.kind = KeyEventKind::Release;
        assert_eq!(action(&release), None);
    }

    #[test]
    fn the_window_steps_within_its_range() {
        assert_eq!(step_window(DEFAULT_WINDOW, true), 4);
        assert_eq!(step_window(DEFAULT_WINDOW, false), 2);
        assert_eq!(step_window(1, false), 1);
        assert_eq!(step_window(MAX_WINDOW_PERIODS, true), MAX_WINDOW_PERIODS);
        let mut w = 1;
        for _ in 0..20 {
            w = step_window(w, true);
        }
        assert_eq!(w, MAX_WINDOW_PERIODS);
    }
}
