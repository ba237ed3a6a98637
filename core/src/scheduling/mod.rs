//! The loop thread's claim on the machine (`[realtime]`'s `priority`,
//! `plant_cpus`/`controller_cpus`, `lock_memory`, `cpu_idle`): what every
//! control framework a lab trusts does (ros2_control's controller manager,
//! dora's `--rt`, LinuxCNC), so that a busy machine does not take the
//! loop's deadlines.
//!
//! A daemon makes its [`Claim`] first, on the thread that will run the loop
//! and before any other thread exists: SCHED_FIFO with
//! `SCHED_RESET_ON_FORK` (every thread it starts after runs at the normal
//! scheduler: telemetry, the CSV and MCAP writers, the checkpoint writer),
//! `mlockall`, the idle keeper, and an affinity that keeps those helpers off
//! the loops' CPUs where there are CPUs to spare. Just before the first
//! tick the thread enters the loop ([`Claim::enter_loop`]): it moves onto
//! its own CPUs and touches its stack; from then the [`LoopThread`] counts
//! its page faults and context switches for the summary. A thread the loop
//! waits on (the Modbus I/O thread) joins the loop's priority
//! ([`join_loop`]). Whatever the machine refuses is a [`SchedulingError`]
//! before the loop starts: exit 2, with the way to allow it.

pub mod idle;
pub mod machine;

use crate::scene::{CpuIdle, Realtime, WaitStrategy};
use machine::{cpu_list, CAP_IPC_LOCK, CAP_SYS_NICE};
use nix::sched::{sched_setaffinity, CpuSet};
use nix::sys::mman::{mlockall, MlockAllFlags};
use nix::sys::resource::{getrusage, Resource, UsageWho};
use nix::unistd::Pid;
use serde::{Deserialize, Serialize};

/// Which daemon's loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Plant,
    Controller,
}

/// The names a refusal gives what was asked, so that it points at what the
/// user wrote: a daemon's scene keys, or `balloon latency`'s flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Keys {
    pub priority: &'static str,
    /// This loop's CPUs.
    pub cpus: &'static str,
    /// The other loop's CPUs.
    pub other_cpus: &'static str,
}

impl Keys {
    /// A daemon's `[realtime]` keys.
    pub fn of(role: Role) -> Self {
        let (cpus, other_cpus) = match role {
            Role::Plant => ("realtime.plant_cpus", "realtime.controller_cpus"),
            Role::Controller => ("realtime.controller_cpus", "realtime.plant_cpus"),
        };
        Self {
            priority: PRIORITY_KEY,
            cpus,
            other_cpus,
        }
    }
}

/// What a loop asks of the machine.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    pub keys: Keys,
    /// 0: the normal scheduler; 1–99: SCHED_FIFO.
    pub priority: u8,
    /// This loop's CPUs (empty: any).
    pub cpus: Vec<usize>,
    /// The other daemon's loop CPUs, kept free of this one's helpers too.
    pub other_cpus: Vec<usize>,
    pub lock_memory: bool,
    pub cpu_idle: CpuIdle,
    /// Whether the wait polls without pause (`spin`): at real-time priority
    /// it must leave a CPU to the rest of the machine.
    pub spins: bool,
}

impl Request {
    pub fn new(realtime: &Realtime, role: Role) -> Self {
        let (cpus, other_cpus) = match role {
            Role::Plant => (&realtime.plant_cpus, &realtime.controller_cpus),
            Role::Controller => (&realtime.controller_cpus, &realtime.plant_cpus),
        };
        Self {
            keys: Keys::of(role),
            priority: realtime.priority,
            cpus: cpus.clone(),
            other_cpus: other_cpus.clone(),
            lock_memory: realtime.lock_memory,
            cpu_idle: realtime.cpu_idle,
            spins: realtime.wait == WaitStrategy::Spin,
        }
    }
}

/// What the machine refused, with the key it refused and how to allow it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SchedulingError {
    #[error("{key} = {cpus:?}: CPU {cpu} is not one this process may run on (it may run on {allowed}); name CPUs from that list")]
    NoSuchCpu {
        key: &'static str,
        cpus: Vec<usize>,
        cpu: usize,
        allowed: String,
    },
    #[error(
        "realtime.wait = \"spin\" with realtime.priority = {priority}: the two loops would poll CPUs {cpus} at \
         real-time priority and leave no CPU to the rest of the machine (the kernel would stall them 50 ms a second); \
         wait \"hybrid\" or \"paced\", or pin the loops so that a CPU is left over"
    )]
    SpinTakesEveryCpu { priority: u8, cpus: String },
    #[error("{key} = {priority}: SCHED_FIFO refused ({error}): {why}")]
    Priority {
        key: &'static str,
        priority: u8,
        error: String,
        why: String,
    },
    #[error("realtime.lock_memory = true: {what}: {why}")]
    Memory { what: String, why: String },
    #[error("realtime.cpu_idle: {0}")]
    CpuIdle(String),
    #[error("{key}: cannot keep threads on CPUs {cpus}: {error}")]
    Affinity {
        key: &'static str,
        cpus: String,
        error: String,
    },
}

/// How to allow real-time priority, for the refusal.
fn priority_hint(key: &str, priority: u8, errno: nix::errno::Errno) -> String {
    let limit = machine::soft_limit(Resource::RLIMIT_RTPRIO);
    let nice = machine::has_capability(CAP_SYS_NICE);
    if errno == nix::errno::Errno::EPERM && (nice == Some(true) || limit.is_none_or(|l| l >= u64::from(priority))) {
        return format!(
            "the limits allow it, so the process's control group has no real-time budget \
             (cpu.rt_runtime_us = 0 in its cgroup, as in a container or a systemd slice); give the group a \
             budget, or set {key} = 0 (the normal scheduler)"
        );
    }
    format!(
        "this process has no CAP_SYS_NICE and RLIMIT_RTPRIO is {}; allow it with `@realtime - rtprio {priority}` in \
         /etc/security/limits.conf (then log in again), `sudo setcap cap_sys_nice+ep <binary>`, or LimitRTPRIO={priority} \
         in a systemd unit; or set {key} = 0 (the normal scheduler)",
        limit.map_or("unlimited".to_string(), |l| l.to_string())
    )
}

/// How to allow locked memory, for the refusal.
fn memory_hint() -> String {
    let limit = machine::soft_limit(Resource::RLIMIT_MEMLOCK);
    format!(
        "this process has no CAP_IPC_LOCK and RLIMIT_MEMLOCK is {}; allow it with `@realtime - memlock unlimited` in \
         /etc/security/limits.conf (then log in again), `sudo setcap cap_ipc_lock+ep <binary>`, or \
         LimitMEMLOCK=infinity in a systemd unit; or set realtime.lock_memory = false",
        limit.map_or("unlimited".to_string(), |l| format!("{} KiB", l / 1024))
    )
}

/// Memory a locked daemon still allocates after its claim (thread stacks,
/// iceoryx2's segments, the recorder's blocks): a limit that leaves less
/// than this would fail an allocation in the middle of a run.
pub const LOCKED_HEADROOM: u64 = 256 << 20;

/// The calling thread's scheduling, as the kernel has it.
fn current_policy() -> (String, u8) {
    // SAFETY: pid 0 is the calling thread.
    let policy = unsafe { libc::sched_getscheduler(0) } & !libc::SCHED_RESET_ON_FORK;
    // SAFETY: a zeroed sched_param is a valid out-parameter.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; `param` is a valid pointer.
    let priority = if unsafe { libc::sched_getparam(0, &mut param) } == 0 {
        u8::try_from(param.sched_priority).unwrap_or(0)
    } else {
        0
    };
    (machine::policy_name(policy).to_string(), priority)
}

/// Put the calling thread at SCHED_FIFO `priority`; the threads it starts
/// from now on run at the normal scheduler.
fn set_fifo(priority: u8, reset_on_fork: bool) -> Result<(), nix::errno::Errno> {
    // SAFETY: a zeroed sched_param is valid; its priority is set below.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    param.sched_priority = i32::from(priority);
    let policy = if reset_on_fork {
        libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK
    } else {
        libc::SCHED_FIFO
    };
    // SAFETY: pid 0 is the calling thread (only it changes); `param` outlives the call.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } == 0 {
        Ok(())
    } else {
        Err(nix::errno::Errno::last())
    }
}

fn cpu_set(cpus: &[usize]) -> CpuSet {
    let mut set = CpuSet::new();
    for &c in cpus {
        // Every index was checked against the process's own set, which
        // CpuSet holds.
        let _ = set.set(c);
    }
    set
}

/// A daemon's hold on the machine for its run: the priority set, memory
/// locked, the CPUs kept awake. Made on the loop's thread before any other.
pub struct Claim {
    request: Request,
    /// The CPUs the process was started with (taskset, cpusets).
    allowed: Vec<usize>,
    idle: idle::Keeper,
}

impl Claim {
    /// Claim what `request` asks for, on the calling thread, or say what
    /// the machine refused.
    pub fn new(request: &Request) -> Result<Self, SchedulingError> {
        let allowed = machine::allowed_cpus();
        check_allowed(request.keys.cpus, &request.cpus, &allowed)?;
        check_allowed(request.keys.other_cpus, &request.other_cpus, &allowed)?;
        let loops = loops_cpus(request, &allowed);
        if request.priority > 0 && request.spins && loops.len() >= allowed.len() {
            return Err(SchedulingError::SpinTakesEveryCpu {
                priority: request.priority,
                cpus: cpu_list(&loops),
            });
        }
        if request.priority > 0 {
            set_fifo(request.priority, true)
                .map_err(|errno| refused(request.keys.priority, request.priority, errno))?;
        }
        if request.lock_memory {
            lock_memory()?;
        }
        let idle = idle::Keeper::start(request.cpu_idle, &request.cpus)?;
        // The helpers this thread starts from now on inherit this: the CPUs
        // no loop runs on, where there are any.
        let rest: Vec<usize> = allowed.iter().copied().filter(|c| !loops.contains(c)).collect();
        if !rest.is_empty() && rest.len() < allowed.len() {
            pin(request.keys.cpus, &rest)?;
        }
        Ok(Self {
            request: request.clone(),
            allowed,
            idle,
        })
    }

    /// The calling thread (the one that made the claim) becomes the loop:
    /// onto its CPUs, its stack touched, its usage counted from here. The
    /// CPUs were checked by the claim; should the kernel refuse them now (a
    /// CPU taken offline), the loop runs where it is, and the report says
    /// where that is.
    pub fn enter_loop(&self) -> LoopThread {
        let cpus = if self.request.cpus.is_empty() {
            &self.allowed
        } else {
            &self.request.cpus
        };
        if let Err(e) = pin(self.request.keys.cpus, cpus) {
            tracing::warn!("{e}");
        }
        touch_stack();
        LoopThread {
            start: std::cell::Cell::new(ThreadUsage::now()),
        }
    }

    /// What the loop thread was granted and what it cost, for the summary
    /// (call it on the loop's thread at the end of the loop).
    pub fn report(&self, thread: &LoopThread) -> LoopScheduling {
        let (policy, priority) = current_policy();
        let used = ThreadUsage::now().since(&thread.start.get());
        LoopScheduling {
            policy,
            priority,
            cpus: cpu_list(&machine::allowed_cpus()),
            locked_bytes: machine::status_bytes("VmLck").unwrap_or(0),
            cpu_idle: self.idle.describe(),
            minor_faults: used.minor_faults,
            major_faults: used.major_faults,
            involuntary_switches: used.involuntary_switches,
            voluntary_switches: used.voluntary_switches,
        }
    }
}

/// Every CPU `key` names is one of the `allowed`.
fn check_allowed(key: &'static str, cpus: &[usize], allowed: &[usize]) -> Result<(), SchedulingError> {
    match cpus.iter().find(|c| !allowed.contains(c)) {
        None => Ok(()),
        Some(&cpu) => Err(SchedulingError::NoSuchCpu {
            key,
            cpus: cpus.to_vec(),
            cpu,
            allowed: cpu_list(allowed),
        }),
    }
}

/// Keep the calling thread (and the threads it starts after) on `cpus`.
fn pin(key: &'static str, cpus: &[usize]) -> Result<(), SchedulingError> {
    sched_setaffinity(Pid::from_raw(0), &cpu_set(cpus)).map_err(|e| SchedulingError::Affinity {
        key,
        cpus: cpu_list(cpus),
        error: e.desc().to_string(),
    })
}

/// The CPUs the two loops may run on together: all the process's CPUs if
/// either is not pinned.
fn loops_cpus(request: &Request, allowed: &[usize]) -> Vec<usize> {
    if request.cpus.is_empty() || request.other_cpus.is_empty() {
        return allowed.to_vec();
    }
    let mut cpus: Vec<usize> = request.cpus.iter().chain(&request.other_cpus).copied().collect();
    cpus.sort_unstable();
    cpus.dedup();
    cpus
}

/// Lock every page the process has and will have, and refuse a limit that
/// leaves too little for what the run still allocates.
fn lock_memory() -> Result<(), SchedulingError> {
    // As the real-time wiki's recipe says: memory the allocator frees stays
    // with the process (no trimming, no mmap of large blocks that munmap
    // gives back), so that a block freed and allocated again on a tick is
    // not mapped, locked and faulted in anew.
    // SAFETY: mallopt only sets the allocator's tunables.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
    }
    mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(|e| SchedulingError::Memory {
        what: format!("mlockall refused ({})", e.desc()),
        why: memory_hint(),
    })?;
    if machine::has_capability(CAP_IPC_LOCK) != Some(true) {
        if let Some(limit) = machine::soft_limit(Resource::RLIMIT_MEMLOCK) {
            let locked = machine::status_bytes("VmLck").unwrap_or(0);
            if limit.saturating_sub(locked) < LOCKED_HEADROOM {
                let _ = nix::sys::mman::munlockall();
                return Err(SchedulingError::Memory {
                    what: format!(
                        "{} MiB locked leaves {} MiB of the limit, and the run needs up to {} MiB more",
                        locked >> 20,
                        limit.saturating_sub(locked) >> 20,
                        LOCKED_HEADROOM >> 20
                    ),
                    why: memory_hint(),
                });
            }
        }
    }
    Ok(())
}

/// How much of the loop thread's stack is touched before the first tick:
/// far more than a tick uses, and well within the main thread's 8 MiB.
const TOUCHED_STACK: usize = 256 * 1024;

/// Touch [`TOUCHED_STACK`] of stack below the caller, so that (locked or
/// not) no tick faults a stack page in.
#[inline(never)]
fn touch_stack() {
    let mut page = [0u8; TOUCHED_STACK];
    for i in (0..TOUCHED_STACK).step_by(4096) {
        // SAFETY: `i` is within `page`.
        unsafe { std::ptr::write_volatile(page.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&page);
}

/// A thread the loop waits on (the Modbus I/O thread) runs at the loop's
/// priority; `priority` 0 leaves it as it is.
pub fn join_loop(priority: u8) -> Result<(), SchedulingError> {
    if priority == 0 {
        return Ok(());
    }
    set_fifo(priority, false).map_err(|errno| refused(PRIORITY_KEY, priority, errno))
}

/// The scene key of the loops' priority.
const PRIORITY_KEY: &str = "realtime.priority";

fn refused(key: &'static str, priority: u8, errno: nix::errno::Errno) -> SchedulingError {
    SchedulingError::Priority {
        key,
        priority,
        error: errno.desc().to_string(),
        why: priority_hint(key, priority, errno),
    }
}

/// A whole process at one priority on `cpus` (the DAQ box in software,
/// which stands in for hardware the PC's load does not reach): the calling
/// thread and every thread it starts after. `keys` name the priority and
/// the CPUs in a refusal (the box's flags).
pub fn whole_process(keys: (&'static str, &'static str), priority: u8, cpus: &[usize]) -> Result<(), SchedulingError> {
    check_allowed(keys.1, cpus, &machine::allowed_cpus())?;
    if !cpus.is_empty() {
        pin(keys.1, cpus)?;
    }
    if priority > 0 {
        set_fifo(priority, false).map_err(|errno| refused(keys.0, priority, errno))?;
    }
    Ok(())
}

/// The loop thread while it runs: its usage when it entered the loop, or
/// when its first tick began.
pub struct LoopThread {
    start: std::cell::Cell<ThreadUsage>,
}

impl LoopThread {
    /// Count from here: what the loop set up before its first tick (a
    /// driver's activation, its histograms, under `mlockall` each mapped
    /// and faulted in at once) is not the tick path's.
    pub fn ticks_begin(&self) {
        self.start.set(ThreadUsage::now());
    }
}

/// A thread's page faults and context switches so far.
#[derive(Debug, Clone, Copy, Default)]
struct ThreadUsage {
    minor_faults: u64,
    major_faults: u64,
    involuntary_switches: u64,
    voluntary_switches: u64,
}

impl ThreadUsage {
    fn now() -> Self {
        getrusage(UsageWho::RUSAGE_THREAD).map_or_else(
            |_| Self::default(),
            |u| {
                let n = |v: libc::c_long| u64::try_from(v).unwrap_or(0);
                Self {
                    minor_faults: n(u.minor_page_faults()),
                    major_faults: n(u.major_page_faults()),
                    involuntary_switches: n(u.involuntary_context_switches()),
                    voluntary_switches: n(u.voluntary_context_switches()),
                }
            },
        )
    }

    fn since(&self, start: &Self) -> Self {
        Self {
            minor_faults: self.minor_faults.saturating_sub(start.minor_faults),
            major_faults: self.major_faults.saturating_sub(start.major_faults),
            involuntary_switches: self.involuntary_switches.saturating_sub(start.involuntary_switches),
            voluntary_switches: self.voluntary_switches.saturating_sub(start.voluntary_switches),
        }
    }
}

/// What a daemon's loop thread was granted and what the run cost it, as
/// the kernel reports them at the end of the loop.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LoopScheduling {
    /// `fifo` or `other` (the normal scheduler).
    pub policy: String,
    /// The real-time priority (0 at the normal scheduler).
    pub priority: u8,
    /// The CPUs the loop thread may run on, as Linux lists them.
    pub cpus: String,
    /// The process's locked memory (`VmLck`), bytes.
    pub locked_bytes: u64,
    /// What kept the loop's CPUs awake.
    pub cpu_idle: String,
    /// The loop thread's page faults from its first tick to the end: minor
    /// (a page mapped in) and major (read from disk).
    pub minor_faults: u64,
    pub major_faults: u64,
    /// Times the kernel took the CPU from the loop thread (involuntary) and
    /// times it gave the CPU up to wait (voluntary).
    pub involuntary_switches: u64,
    pub voluntary_switches: u64,
}

/// One line for a person: `fifo 80 on CPUs 1, 14.2 MiB locked, 0 page
/// faults (0 major), 3 preemptions`.
pub fn describe(g: &LoopScheduling) -> String {
    let policy = match g.policy.as_str() {
        "other" => "normal scheduler".to_string(),
        p => format!("{p} {}", g.priority),
    };
    format!(
        "{policy} on CPUs {}, {:.1} MiB locked, {} page faults ({} major), {} preemptions, idle: {}",
        g.cpus,
        g.locked_bytes as f64 / (1u64 << 20) as f64,
        g.minor_faults + g.major_faults,
        g.major_faults,
        g.involuntary_switches,
        g.cpu_idle
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(cpus: &[usize], other: &[usize]) -> Request {
        Request {
            keys: Keys::of(Role::Plant),
            priority: 0,
            cpus: cpus.to_vec(),
            other_cpus: other.to_vec(),
            lock_memory: false,
            cpu_idle: CpuIdle::Os,
            spins: false,
        }
    }

    #[test]
    fn a_cpu_the_process_may_not_use_is_refused_by_key() {
        let allowed = machine::allowed_cpus();
        let missing = allowed.last().unwrap() + 1;
        let refused = std::thread::spawn(move || Claim::new(&request(&[missing], &[])).err())
            .join()
            .unwrap();
        match refused {
            Some(SchedulingError::NoSuchCpu { key, cpu, .. }) => {
                assert_eq!((key, cpu), ("realtime.plant_cpus", missing));
            }
            other => panic!("{other:?}"),
        }
        let other = std::thread::spawn(move || Claim::new(&request(&[], &[missing])).err().map(|e| e.to_string()))
            .join()
            .unwrap()
            .unwrap();
        assert!(other.starts_with("realtime.controller_cpus"), "{other}");
    }

    #[test]
    fn the_loops_cpus_are_every_cpu_unless_both_are_pinned() {
        let all = [0, 1, 2, 3];
        assert_eq!(loops_cpus(&request(&[1], &[]), &all), all);
        assert_eq!(loops_cpus(&request(&[3, 1], &[1, 2]), &all), [1, 2, 3]);
    }

    #[test]
    fn the_loop_thread_is_pinned_where_asked_and_counts_from_its_first_tick() {
        let cpu = *machine::allowed_cpus().last().unwrap();
        let (cpus, policy, faults) = std::thread::spawn(move || {
            let claim = Claim::new(&request(&[cpu], &[])).unwrap();
            let thread = claim.enter_loop();
            let report = claim.report(&thread);
            (report.cpus, report.policy, report.major_faults)
        })
        .join()
        .unwrap();
        assert_eq!(cpus, cpu.to_string());
        assert_eq!(policy, "other");
        assert_eq!(faults, 0);
    }
}
