//! The machine's processes as `/proc` lists them: which serve a loop's
//! instance (the tests' checks, `balloon monitor`'s view of the daemons'
//! loop threads).

use std::path::Path;

/// Processes whose command line mentions `instance` (this process aside):
/// a launch's supervisor and daemons carry it.
pub fn processes_of(instance: &str) -> Vec<String> {
    let me = std::process::id() as i32;
    command_lines()
        .into_iter()
        .filter(|(pid, args)| *pid != me && args.iter().any(|a| a.contains(instance)))
        .map(|(_, args)| args.join(" "))
        .collect()
}

/// PIDs of `program` (`balloon-plant`, `balloon-controller`) serving `instance`.
pub fn pids(program: &str, instance: &str) -> Vec<i32> {
    command_lines()
        .into_iter()
        .filter(|(_, args)| args.first().is_some_and(|a| a.ends_with(program)) && args.iter().any(|a| a == instance))
        .map(|(pid, _)| pid)
        .collect()
}

/// Send `signal` to every `program` serving `instance`; how many there were.
pub fn signal_all(program: &str, instance: &str, signal: nix::sys::signal::Signal) -> usize {
    let found = pids(program, instance);
    for &pid in &found {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), signal);
    }
    found.len()
}

/// Every process's id and arguments (from `/proc/PID/cmdline`; a zombie's
/// are empty).
fn command_lines() -> Vec<(i32, Vec<String>)> {
    processes(|pid, dir| {
        let cmdline = std::fs::read(dir.join("cmdline")).ok()?;
        let args = cmdline
            .split(|&b| b == 0)
            .filter(|a| !a.is_empty())
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        Some((pid, args))
    })
}

/// `read` of every process (its id and its `/proc/PID` folder) that it
/// tells something of.
pub fn processes<T>(read: impl Fn(i32, &Path) -> Option<T>) -> Vec<T> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|entry| read(entry.file_name().to_str()?.parse().ok()?, &entry.path()))
        .collect()
}
