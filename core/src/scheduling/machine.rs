//! What the machine allows this process: its capabilities, its limits and
//! the CPUs it may run on, read from the kernel so that a refusal can say
//! what to change.

use nix::sched::{sched_getaffinity, CpuSet};
use nix::sys::resource::{getrlimit, Resource, RLIM_INFINITY};
use nix::unistd::Pid;

/// `CAP_IPC_LOCK`: lock any amount of memory.
pub const CAP_IPC_LOCK: u32 = 14;
/// `CAP_SYS_NICE`: any real-time priority.
pub const CAP_SYS_NICE: u32 = 23;

/// Whether this thread holds the capability (`CapEff` in its status), or
/// `None` where the kernel does not say.
pub fn has_capability(bit: u32) -> Option<bool> {
    let status = std::fs::read_to_string("/proc/thread-self/status").ok()?;
    let hex = status.lines().find_map(|l| l.strip_prefix("CapEff:"))?.trim();
    Some((u64::from_str_radix(hex, 16).ok()? >> bit) & 1 == 1)
}

/// A resource limit's soft value, `None` for unlimited (or unknown).
pub fn soft_limit(resource: Resource) -> Option<u64> {
    match getrlimit(resource) {
        Ok((soft, _)) if soft != RLIM_INFINITY => Some(soft),
        _ => None,
    }
}

/// The CPUs the calling thread may run on, ascending.
pub fn allowed_cpus() -> Vec<usize> {
    sched_getaffinity(Pid::from_raw(0)).map_or_else(|_| Vec::new(), |set| members(&set))
}

/// The CPUs in `set`, ascending.
pub fn members(set: &CpuSet) -> Vec<usize> {
    (0..CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect()
}

/// A scheduling policy's name, as `summary.json` and `balloon monitor` give it.
pub fn policy_name(policy: i32) -> &'static str {
    match policy {
        libc::SCHED_OTHER => "other",
        libc::SCHED_FIFO => "fifo",
        libc::SCHED_RR => "rr",
        libc::SCHED_BATCH => "batch",
        libc::SCHED_IDLE => "idle",
        _ => "unknown",
    }
}

/// CPUs as Linux lists them: `0-2,5`.
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let start = cpus[i];
        while i + 1 < cpus.len() && cpus[i + 1] == cpus[i] + 1 {
            i += 1;
        }
        parts.push(if cpus[i] == start {
            start.to_string()
        } else {
            format!("{start}-{}", cpus[i])
        });
        i += 1;
    }
    parts.join(",")
}

/// CPUs written as Linux lists them (`0-2,5`, `` for none), back into
/// indices in the order written; `None` if `text` is not such a list.
pub fn parse_cpu_list(text: &str) -> Option<Vec<usize>> {
    let mut cpus = Vec::new();
    for part in text.split(',').filter(|p| !p.trim().is_empty()) {
        let (lo, hi): (usize, usize) = match part.split_once('-') {
            Some((lo, hi)) => (lo.trim().parse().ok()?, hi.trim().parse().ok()?),
            None => {
                let c = part.trim().parse().ok()?;
                (c, c)
            }
        };
        // A range is at most the CPUs Linux can name (not a runaway list).
        if lo > hi || hi - lo >= crate::scene::CPU_LIMIT {
            return None;
        }
        cpus.extend(lo..=hi);
    }
    Some(cpus)
}

/// A kB figure of this process's `/proc/self/status` (`VmLck`, `VmRSS`), in bytes.
pub fn status_bytes(key: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb = status
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))?
        .trim()
        .trim_end_matches("kB")
        .trim();
    kb.parse::<u64>().ok().map(|k| k * 1024)
}

/// The machine's cpuidle driver, `None` where it has none (a VM whose idle
/// CPUs simply halt).
pub fn cpuidle_driver() -> Option<String> {
    let driver = std::fs::read_to_string("/sys/devices/system/cpu/cpuidle/current_driver").ok()?;
    let driver = driver.trim();
    (!driver.is_empty() && driver != "none").then(|| driver.to_string())
}

/// The real-time bandwidth: µs of each second real-time threads may run
/// on a CPU (`None`: unlimited or unknown).
pub fn rt_runtime_us() -> Option<i64> {
    let text = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us").ok()?;
    text.trim().parse::<i64>().ok().filter(|&us| us >= 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_are_written_as_linux_writes_them() {
        assert_eq!(cpu_list(&[]), "");
        assert_eq!(cpu_list(&[3]), "3");
        assert_eq!(cpu_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        for cpus in [vec![], vec![3], vec![0, 1, 2, 5, 7, 8]] {
            assert_eq!(parse_cpu_list(&cpu_list(&cpus)), Some(cpus));
        }
        assert_eq!(parse_cpu_list("1, 3"), Some(vec![1, 3]));
        for bad in ["a", "1-", "3-1", "-1", "0-100000"] {
            assert_eq!(parse_cpu_list(bad), None, "{bad}");
        }
    }

    #[test]
    fn the_process_reads_its_own_cpus_and_memory() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        // A CPU quota may leave fewer CPUs' worth of time than CPUs to run on.
        assert!(cpus.len() >= std::thread::available_parallelism().unwrap().get());
        assert!(status_bytes("VmRSS").unwrap() > 0);
        assert!(status_bytes("NoSuchKey").is_none());
    }
}
