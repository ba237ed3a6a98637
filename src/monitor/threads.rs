//! The daemons' loop threads as the kernel has them: the policy, priority
//! and CPUs they were granted, the memory locked, and what the run has cost
//! them so far (page faults, preemptions). Read from `/proc`, which the
//! monitor can: it runs on the loop's machine, as iceoryx2's shared memory
//! does. Each daemon's loop is its main thread.

use serde::Serialize;

/// One daemon's loop thread.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopThread {
    /// `plant` or `controller`.
    pub daemon: &'static str,
    pub pid: i32,
    /// `fifo`, `rr`, `other`, `batch` or `idle`.
    pub policy: &'static str,
    /// The real-time priority (0 at the normal scheduler).
    pub priority: u32,
    /// The CPUs it may run on, as Linux lists them.
    pub cpus: String,
    /// The process's locked memory, KiB.
    pub locked_kib: u64,
    /// Since the thread started (its set-up included): page faults minor
    /// and major, and the times the kernel took the CPU from it.
    pub minor_faults: u64,
    pub major_faults: u64,
    pub involuntary_switches: u64,
}

/// The loop threads of `instance`'s daemons that are running now.
pub fn read(instance: &str) -> Vec<LoopThread> {
    [("plant", "balloon-plant"), ("controller", "balloon-controller")]
        .into_iter()
        .filter_map(|(daemon, program)| {
            let pid = *crate::procfs::pids(program, instance).first()?;
            of(daemon, pid)
        })
        .collect()
}

fn of(daemon: &'static str, pid: i32) -> Option<LoopThread> {
    let task = format!("/proc/{pid}/task/{pid}");
    let stat = std::fs::read_to_string(format!("{task}/stat")).ok()?;
    // pid (comm) state ...: the fields after the last ')', the 3rd on.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let field = |n: usize| fields.get(n - 3).and_then(|f| f.parse::<u64>().ok());
    let status = std::fs::read_to_string(format!("{task}/status")).ok()?;
    let line = |key: &str| status.lines().find_map(|l| l.strip_prefix(key)).map(str::trim);
    let policy = crate::scheduling::machine::policy_name(i32::try_from(field(41)?).ok()?);
    Some(LoopThread {
        daemon,
        pid,
        policy,
        priority: u32::try_from(field(40)?).ok()?,
        cpus: line("Cpus_allowed_list:")?.to_string(),
        locked_kib: line("VmLck:").and_then(|v| v.trim_end_matches("kB").trim().parse().ok())?,
        minor_faults: field(10)?,
        major_faults: field(12)?,
        involuntary_switches: line("nonvoluntary_ctxt_switches:")?.parse().ok()?,
    })
}

/// How often the dashboard looks again (finding the daemons reads every
/// process's command line).
pub const REFRESH: std::time::Duration = std::time::Duration::from_secs(1);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_thread_reads_as_the_kernel_has_it() {
        let me = std::process::id() as i32;
        let t = of("plant", me).unwrap();
        // The test harness's main thread, at the normal scheduler.
        assert_eq!((t.policy, t.priority), ("other", 0));
        assert!(!t.cpus.is_empty());
        assert!(t.minor_faults > 0);
    }
}
