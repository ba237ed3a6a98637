//! A program in a real terminal: a detached tmux session on a server of
//! its own (`tmux -L`), so a test can read the screen as a user sees it,
//! type keys, and learn how the program exited. CI needs `tmux` installed.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// How often the screen or the exit is polled while waiting.
const POLL: Duration = Duration::from_millis(50);

/// One pane running one program; the server is killed when dropped.
pub struct Tmux {
    server: String,
    config: PathBuf,
    /// Where the program's exit status is written when it exits.
    status: PathBuf,
}

impl Tmux {
    /// Run `program args` in a `width`×`height` terminal, with no status
    /// line (the program gets every row). A shell between tmux and the
    /// program writes its exit status to a file: tmux 3.3 does not always
    /// reap a pane's process, and then never reports its status.
    pub fn start(server: &str, width: u16, height: u16, program: &std::path::Path, args: &[&str]) -> Self {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
        let config = dir.join(format!("{server}.tmux.conf"));
        std::fs::write(&config, "set -g remain-on-exit on\nset -g status off\n").unwrap();
        let status = dir.join(format!("{server}.status"));
        let _ = std::fs::remove_file(&status);
        let tmux = Self {
            server: server.to_string(),
            config,
            status,
        };
        let (w, h) = (width.to_string(), height.to_string());
        let script = format!("\"$0\" \"$@\"; echo $? > '{}'", tmux.status.display());
        let mut command = vec![
            "new-session",
            "-d",
            "-s",
            "main",
            "-x",
            &w,
            "-y",
            &h,
            "--",
            "sh",
            "-c",
            &script,
        ];
        command.push(program.to_str().unwrap());
        command.extend_from_slice(args);
        let out = tmux.tmux(&command);
        assert!(out.status.success(), "tmux: {}", String::from_utf8_lossy(&out.stderr));
        tmux
    }

    fn tmux(&self, args: &[&str]) -> Output {
        Command::new("tmux")
            .args(["-L", &self.server, "-f"])
            .arg(&self.config)
            .args(args)
            .output()
            .expect("tmux runs (apt-get install tmux)")
    }

    /// The screen as text, one line a row.
    pub fn capture(&self) -> String {
        let out = self.tmux(&["capture-pane", "-p", "-t", "main"]);
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Type `keys` literally.
    pub fn send(&self, keys: &str) {
        let out = self.tmux(&["send-keys", "-t", "main", "-l", keys]);
        assert!(out.status.success(), "tmux: {}", String::from_utf8_lossy(&out.stderr));
    }

    /// The program's process id (the child of the pane's shell).
    pub fn pid(&self) -> i32 {
        let out = self.tmux(&["display-message", "-p", "-t", "main", "#{pane_pid}"]);
        let shell = String::from_utf8_lossy(&out.stdout).trim().to_string();
        let children = std::fs::read_to_string(format!("/proc/{shell}/task/{shell}/children")).unwrap();
        children.split_whitespace().next().unwrap().parse().unwrap()
    }

    /// The CPU time the program has used so far (user and system,
    /// `/proc/<pid>/stat`), in seconds.
    pub fn cpu_seconds(&self) -> f64 {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid())).unwrap();
        // The fields after the command name, which is in parentheses.
        let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
        let ticks: u64 = fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap();
        let out = Command::new("getconf").arg("CLK_TCK").output().unwrap();
        let hz: f64 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
        ticks as f64 / hz
    }

    /// The screen once `ready` holds for it; panics with the last screen
    /// after `timeout`.
    pub fn wait_for(&self, timeout: Duration, ready: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let screen = self.capture();
            if ready(&screen) {
                return screen;
            }
            assert!(Instant::now() < deadline, "the screen never got ready:\n{screen}");
            std::thread::sleep(POLL);
        }
    }

    /// The program's exit status once it exits; panics after `timeout`.
    pub fn wait_exit(&self, timeout: Duration) -> i32 {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(text) = std::fs::read_to_string(&self.status) {
                if let Ok(status) = text.trim().parse() {
                    return status;
                }
            }
            assert!(
                Instant::now() < deadline,
                "still running after {timeout:?}:\n{}",
                self.capture()
            );
            std::thread::sleep(POLL);
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.tmux(&["kill-server"]);
        let _ = std::fs::remove_file(&self.config);
        let _ = std::fs::remove_file(&self.status);
    }
}

/// `balloon monitor --instance INSTANCE` in a `width`×`height` terminal.
pub fn monitor(instance: &str, width: u16, height: u16) -> Tmux {
    let server = format!("{instance}-{width}x{height}");
    Tmux::start(
        &server,
        width,
        height,
        &super::bins::bin("balloon"),
        &["monitor", "--instance", instance],
    )
}
