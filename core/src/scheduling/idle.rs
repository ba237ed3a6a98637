//! Keeping the loop's CPUs out of deep idle (`realtime.cpu_idle`).
//!
//! An idle CPU is slow to wake: a deep C-state on a rig's PC, a halted
//! virtual CPU on a VM (here tens of µs, now and then milliseconds). The
//! cpuidle governor keeps to shallow states while `/dev/cpu_dma_latency`
//! is held at 0; a machine without a cpuidle driver ignores it, and there a
//! thread that polls at `SCHED_IDLE` on each loop CPU keeps the CPU running
//! (the loop preempts it at once: it runs only when nothing else would).

use super::SchedulingError;
use crate::scene::CpuIdle;
use nix::sched::{sched_setaffinity, CpuSet};
use nix::unistd::Pid;
use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// What holds the CPUs awake, for as long as it lives.
pub enum Keeper {
    Nothing,
    /// The open `/dev/cpu_dma_latency`: the request lasts while it is open.
    DmaLatency {
        _held: std::fs::File,
    },
    Pollers {
        stop: Arc<AtomicBool>,
        threads: Vec<JoinHandle<()>>,
    },
}

/// The PM QoS device the cpuidle governors read.
const DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// A poll thread needs next to no stack (and under `mlockall` every byte of
/// a stack is locked).
const POLLER_STACK: usize = 64 * 1024;

impl Keeper {
    /// Start what `mode` asks for on `cpus` (the loop's).
    pub fn start(mode: CpuIdle, cpus: &[usize]) -> Result<Self, SchedulingError> {
        match mode {
            CpuIdle::Os => Ok(Self::Nothing),
            CpuIdle::Shallow => {
                let mut file = std::fs::OpenOptions::new()
                    .write(true)
                    .open(DMA_LATENCY)
                    .map_err(|e| SchedulingError::CpuIdle(format!("cannot open {DMA_LATENCY}: {e}")))?;
                file.write_all(&0i32.to_ne_bytes())
                    .map_err(|e| SchedulingError::CpuIdle(format!("cannot write {DMA_LATENCY}: {e}")))?;
                if super::machine::cpuidle_driver().is_none() {
                    tracing::warn!(
                        "realtime.cpu_idle = \"shallow\": this machine has no cpuidle driver, so {DMA_LATENCY} \
                         changes nothing here; \"poll\" keeps its CPUs awake"
                    );
                }
                Ok(Self::DmaLatency { _held: file })
            }
            CpuIdle::Poll => {
                let stop = Arc::new(AtomicBool::new(false));
                let mut threads = Vec::new();
                for &cpu in cpus {
                    let flag = Arc::clone(&stop);
                    let spawned = std::thread::Builder::new()
                        .name(format!("idle-poll-{cpu}"))
                        .stack_size(POLLER_STACK)
                        .spawn(move || poll_while_idle(cpu, &flag));
                    match spawned {
                        Ok(t) => threads.push(t),
                        Err(e) => {
                            stop.store(true, Ordering::Relaxed);
                            return Err(SchedulingError::CpuIdle(format!("cannot start a poll thread: {e}")));
                        }
                    }
                }
                Ok(Self::Pollers { stop, threads })
            }
        }
    }

    /// What is holding the CPUs awake, in a word for the summary.
    pub fn describe(&self) -> String {
        match self {
            Self::Nothing => "os".into(),
            Self::DmaLatency { .. } => match super::machine::cpuidle_driver() {
                Some(driver) => format!("cpu_dma_latency held at 0 ({driver})"),
                None => "cpu_dma_latency held at 0 (no cpuidle driver: no effect)".into(),
            },
            Self::Pollers { threads, .. } => format!("{} SCHED_IDLE poll thread(s)", threads.len()),
        }
    }
}

impl Drop for Keeper {
    fn drop(&mut self) {
        if let Self::Pollers { stop, threads } = self {
            stop.store(true, Ordering::Relaxed);
            for t in threads.drain(..) {
                let _ = t.join();
            }
        }
    }
}

/// On `cpu`, at `SCHED_IDLE`, poll until `stop`: the CPU never halts.
fn poll_while_idle(cpu: usize, stop: &AtomicBool) {
    let mut set = CpuSet::new();
    let pinned = set.set(cpu).is_ok() && sched_setaffinity(Pid::from_raw(0), &set).is_ok();
    // SAFETY: a zeroed sched_param is valid for SCHED_IDLE (priority 0).
    let param: libc::sched_param = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; `param` outlives the call.
    let idle = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0;
    if !(pinned && idle) {
        tracing::warn!("the poll thread for CPU {cpu} could not be pinned at SCHED_IDLE; it stops");
        return;
    }
    while !stop.load(Ordering::Relaxed) {
        std::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read as _;

    /// The CPU-wide PM QoS request in force, µs (what the governors read).
    fn dma_latency_in_force() -> i32 {
        let mut bytes = [0u8; 4];
        std::fs::File::open(DMA_LATENCY)
            .unwrap()
            .read_exact(&mut bytes)
            .unwrap();
        i32::from_ne_bytes(bytes)
    }

    #[test]
    fn shallow_holds_the_latency_request_at_0_while_it_lives() {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            // The device is root's: the refusal names it.
            let refused = Keeper::start(CpuIdle::Shallow, &[]).err().unwrap().to_string();
            assert!(refused.contains(DMA_LATENCY), "{refused}");
            return;
        }
        let before = dma_latency_in_force();
        let keeper = Keeper::start(CpuIdle::Shallow, &[]).unwrap();
        assert_eq!(dma_latency_in_force(), 0);
        drop(keeper);
        assert_eq!(dma_latency_in_force(), before);
    }

    #[test]
    fn poll_threads_sit_on_their_cpus_at_sched_idle_and_stop_with_the_keeper() {
        let cpu = *super::super::machine::allowed_cpus().last().unwrap();
        let keeper = Keeper::start(CpuIdle::Poll, &[cpu]).unwrap();
        let name = format!("idle-poll-{cpu}");
        // The thread pins itself first: wait for it to have (its first act).
        let found = (0..1000).find_map(|_| {
            let seen = std::fs::read_dir("/proc/self/task").unwrap().find_map(|task| {
                let dir = task.ok()?.path();
                let comm = std::fs::read_to_string(dir.join("comm")).ok()?;
                (comm.trim() == name).then_some(dir)
            })?;
            let stat = std::fs::read_to_string(seen.join("stat")).ok()?;
            let fields: Vec<String> = stat.rsplit_once(") ")?.1.split_whitespace().map(String::from).collect();
            let status = std::fs::read_to_string(seen.join("status")).ok()?;
            let cpus = status
                .lines()
                .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))?
                .trim()
                .to_string();
            // policy is the 41st field: SCHED_IDLE once the thread has set it.
            (fields[38] == libc::SCHED_IDLE.to_string())
                .then_some(cpus)
                .or_else(|| {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                    None
                })
        });
        assert_eq!(found.as_deref(), Some(cpu.to_string().as_str()));
        assert!(keeper.describe().contains("1 SCHED_IDLE poll thread"));
        drop(keeper);
    }
}
