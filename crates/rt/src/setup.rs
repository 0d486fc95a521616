//! Real-time set-up: SCHED_FIFO, CPU pinning, mlockall, cpu_dma_latency.

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::Write;

use nix::errno::Errno;
use nix::sched::{CpuSet, sched_setaffinity};
use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::unistd::{Pid, Uid};

const DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// What [`apply`] should set up.
///
/// `priority` and `cpu` act on the *calling thread* (threads it spawns later
/// inherit them); `lock_memory` acts on the whole process; `dma_latency` acts
/// on the whole machine for as long as the returned [`RtGuard`] lives.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority 1..=99; `None` leaves the thread's policy alone.
    pub priority: Option<u8>,
    /// Pin the calling thread to this CPU.
    pub cpu: Option<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub lock_memory: bool,
    /// Hold `/dev/cpu_dma_latency` at 0 so CPUs stay out of deep C-states.
    pub dma_latency: bool,
}

/// Result of one set-up item.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Done; says what, e.g. "SCHED_FIFO priority 80".
    Applied(String),
    /// The request did not ask for this item.
    NotRequested,
    /// Not done; says why, with the errno text and what to change.
    Failed(String),
}

impl Outcome {
    /// True unless the item was requested and failed.
    pub fn is_ok(&self) -> bool {
        !matches!(self, Outcome::Failed(_))
    }
}

/// What [`apply`] did, item by item. `Display` prints one line per item.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    pub scheduling: Outcome,
    pub affinity: Outcome,
    pub memory_lock: Outcome,
    pub dma_latency: Outcome,
}

impl RtReport {
    /// True if every requested item was applied.
    pub fn all_applied(&self) -> bool {
        self.items().iter().all(|(_, outcome)| outcome.is_ok())
    }

    /// `(item, reason)` for every requested item that failed.
    pub fn failures(&self) -> Vec<(&'static str, &str)> {
        self.items()
            .into_iter()
            .filter_map(|(item, outcome)| match outcome {
                Outcome::Failed(why) => Some((item, why.as_str())),
                _ => None,
            })
            .collect()
    }

    fn items(&self) -> [(&'static str, &Outcome); 4] {
        [
            ("scheduling", &self.scheduling),
            ("affinity", &self.affinity),
            ("memory lock", &self.memory_lock),
            ("dma latency", &self.dma_latency),
        ]
    }
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, (item, outcome)) in self.items().into_iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            match outcome {
                Outcome::Applied(what) => write!(f, "  {item:<12} {what}: applied")?,
                Outcome::NotRequested => write!(f, "  {item:<12} not requested")?,
                Outcome::Failed(why) => write!(f, "  {item:<12} {why}")?,
            }
        }
        Ok(())
    }
}

/// Keeps machine-wide settings alive: the open `/dev/cpu_dma_latency` fd.
///
/// Dropping the guard closes the fd and the kernel drops the latency request.
/// Bind it to a named variable: `let (report, _guard) = apply(..)`. The `_`
/// pattern would drop it on the spot.
#[derive(Debug)]
#[must_use = "dropping the RtGuard releases the cpu_dma_latency request"]
pub struct RtGuard {
    dma_latency: Option<File>,
}

impl RtGuard {
    /// True while this guard holds `/dev/cpu_dma_latency` at 0.
    pub fn holds_dma_latency(&self) -> bool {
        self.dma_latency.is_some()
    }
}

/// Applies `req` to the calling thread / process. Never panics: each item
/// reports `Applied`, `NotRequested` or `Failed` with an actionable reason.
///
/// Order: memory first (faulting in every mapping is slow and should not run
/// at RT priority), then the latency request, then pinning, and SCHED_FIFO
/// last so the set-up itself never competes at RT priority.
pub fn apply(req: &RtRequest) -> (RtReport, RtGuard) {
    let memory_lock = requested(req.lock_memory, lock_memory);
    let (dma_latency, dma_file) = if req.dma_latency {
        hold_dma_latency()
    } else {
        (Outcome::NotRequested, None)
    };
    let affinity = req.cpu.map_or(Outcome::NotRequested, pin_to_cpu);
    let scheduling = req.priority.map_or(Outcome::NotRequested, set_fifo);
    let report = RtReport {
        scheduling,
        affinity,
        memory_lock,
        dma_latency,
    };
    (
        report,
        RtGuard {
            dma_latency: dma_file,
        },
    )
}

fn requested(wanted: bool, f: impl FnOnce() -> Outcome) -> Outcome {
    if wanted { f() } else { Outcome::NotRequested }
}

// ---- scheduling -----------------------------------------------------------

fn set_fifo(priority: u8) -> Outcome {
    use thread_priority::{
        Error, RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue,
        ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
    };
    let policy = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    let out_of_range = |range: std::ops::RangeInclusive<i32>| {
        Outcome::Failed(format!(
            "SCHED_FIFO priority {priority} is out of range (valid: {}..={})",
            range.start(),
            range.end()
        ))
    };
    // For the real-time policies the crate's cross-platform value is the POSIX priority
    // itself, checked against sched_get_priority_min/max.
    let value = match ThreadPriorityValue::try_from(priority) {
        Ok(v) if priority > 0 => v,
        _ => return out_of_range(1..=99),
    };
    // Per thread (pthread_setschedparam on the calling thread), which is what we mean.
    match set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        policy,
    ) {
        Ok(()) => Outcome::Applied(format!("SCHED_FIFO priority {priority}")),
        Err(Error::PriorityNotInRange(range)) => out_of_range(range),
        Err(Error::OS(code)) => {
            let err = Errno::from_raw(code);
            Outcome::Failed(format!(
                "SCHED_FIFO priority {priority} failed: {} ({})",
                errno_text(err),
                fifo_hint(err)
            ))
        }
        Err(e) => Outcome::Failed(format!("SCHED_FIFO priority {priority} failed: {e}")),
    }
}

fn fifo_hint(err: Errno) -> String {
    match err {
        Errno::EPERM if Uid::effective().is_root() => {
            "running as root, so CAP_SYS_NICE was probably dropped \
             (container: add --cap-add=SYS_NICE) or RT group scheduling gives this cgroup no \
             cpu.rt_runtime_us"
                .to_owned()
        }
        Errno::EPERM => format!(
            "run as root or grant CAP_SYS_NICE / an rtprio limit: RLIMIT_RTPRIO is {}, \
             raise it with `ulimit -r 99` or systemd LimitRTPRIO=99",
            fmt_limit(rtprio_limit(), |v| v.to_string())
        ),
        _ => "unexpected; check the kernel log".to_owned(),
    }
}

// ---- affinity -------------------------------------------------------------

fn pin_to_cpu(cpu: usize) -> Outcome {
    let online = online_cpus();
    if cpu >= online {
        return Outcome::Failed(format!(
            "CPU {cpu} does not exist: online CPU count is {online} (valid: 0..={})",
            online.saturating_sub(1)
        ));
    }
    let mut set = CpuSet::new();
    if let Err(err) = set.set(cpu) {
        return Outcome::Failed(format!(
            "CPU {cpu} does not fit a {}-CPU affinity mask: {}",
            CpuSet::count(),
            errno_text(err)
        ));
    }
    // Pid 0 = the calling thread (sched_setaffinity is per-thread on Linux).
    match sched_setaffinity(Pid::from_raw(0), &set) {
        Ok(()) => Outcome::Applied(format!("pinned to CPU {cpu} (of {online} online)")),
        Err(err) => Outcome::Failed(format!(
            "sched_setaffinity(CPU {cpu}) failed: {} ({})",
            errno_text(err),
            affinity_hint(err)
        )),
    }
}

fn affinity_hint(err: Errno) -> &'static str {
    match err {
        Errno::EINVAL => {
            "the CPU is offline or outside this process's allowed set: check the cgroup cpuset, \
             taskset and `cat /sys/devices/system/cpu/online`"
        }
        Errno::EPERM => "not permitted to change this thread's affinity (needs CAP_SYS_NICE)",
        _ => "unexpected; check the kernel log",
    }
}

/// Number of online CPUs (at least 1).
fn online_cpus() -> usize {
    // SAFETY: sysconf has no memory-safety preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).unwrap_or(1).max(1)
}

// ---- memory lock ----------------------------------------------------------

fn lock_memory() -> Outcome {
    match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        Ok(()) => Outcome::Applied("mlockall(MCL_CURRENT|MCL_FUTURE)".to_owned()),
        Err(err) => Outcome::Failed(format!(
            "mlockall(MCL_CURRENT|MCL_FUTURE) failed: {} ({})",
            errno_text(err),
            mlock_hint(err)
        )),
    }
}

fn mlock_hint(err: Errno) -> String {
    let limit = fmt_limit(memlock_limit(), fmt_bytes);
    match err {
        Errno::ENOMEM if Uid::effective().is_root() => format!(
            "running as root, so RLIMIT_MEMLOCK ({limit}) only applies if CAP_IPC_LOCK was \
             dropped (container: add --cap-add=IPC_LOCK); otherwise RAM or the memory cgroup \
             limit is too small for every mapping"
        ),
        // Without CAP_IPC_LOCK the kernel compares the limit with the whole
        // virtual size (VmSize), reserved-but-untouched mappings included.
        Errno::ENOMEM | Errno::EPERM => format!(
            "RLIMIT_MEMLOCK is {limit} but MCL_CURRENT needs the whole virtual size, {}: \
             raise it with `ulimit -l unlimited` or systemd LimitMEMLOCK=infinity, or run \
             as root; MCL_FUTURE also locks every thread stack in full, so keep stacks small",
            virtual_size().map_or_else(|| "unknown".to_owned(), fmt_bytes)
        ),
        _ => "unexpected; check the kernel log".to_owned(),
    }
}

// ---- cpu_dma_latency ------------------------------------------------------

fn hold_dma_latency() -> (Outcome, Option<File>) {
    match open_dma_latency() {
        Ok(file) => (
            Outcome::Applied(format!("{DMA_LATENCY_PATH} held at 0 us")),
            Some(file),
        ),
        Err(err) => {
            let errno = Errno::from_raw(err.raw_os_error().unwrap_or(0));
            let why = format!(
                "{DMA_LATENCY_PATH} failed: {} ({})",
                errno_text(errno),
                dma_hint(errno)
            );
            (Outcome::Failed(why), None)
        }
    }
}

/// Opens the PM QoS device and requests 0 us exit latency. The kernel keeps
/// the request while this fd is open and drops it on close.
fn open_dma_latency() -> std::io::Result<File> {
    let mut file = OpenOptions::new().write(true).open(DMA_LATENCY_PATH)?;
    // The kernel reads a binary s32 when exactly 4 bytes are written.
    file.write_all(&0i32.to_ne_bytes())?;
    Ok(file)
}

fn dma_hint(err: Errno) -> &'static str {
    match err {
        Errno::ENOENT => {
            "device missing: containers usually lack it (pass it in with --device) or the \
             kernel has no PM QoS; deep C-state exits may add tens of us of jitter"
        }
        Errno::EACCES | Errno::EPERM => "the device is root-only, mode 0600; run as root",
        _ => "unexpected; check the kernel log",
    }
}

// ---- helpers --------------------------------------------------------------

fn memlock_limit() -> Option<u64> {
    // SAFETY: `lim` is a valid, writable rlimit.
    soft_limit(|lim| unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, lim) })
}

fn rtprio_limit() -> Option<u64> {
    // SAFETY: `lim` is a valid, writable rlimit.
    soft_limit(|lim| unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, lim) })
}

/// Soft limit read by `getrlimit`, `None` if unlimited (or unreadable). Takes
/// the call as a closure because the resource type differs between libcs.
fn soft_limit(getrlimit: impl FnOnce(&mut libc::rlimit) -> libc::c_int) -> Option<u64> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    let ok = getrlimit(&mut lim) == 0;
    (ok && lim.rlim_cur != libc::RLIM_INFINITY).then_some(lim.rlim_cur)
}

/// The C library's message for `err` (strerror), e.g. "Cannot allocate
/// memory": the text engineers know from shell tools and man pages.
fn errno_text(err: Errno) -> String {
    let code = err as i32;
    let text = std::io::Error::from_raw_os_error(code).to_string();
    // std appends " (os error N)"; the errno name is enough here.
    match text.strip_suffix(&format!(" (os error {code})")) {
        Some(message) => message.to_owned(),
        None => text,
    }
}

/// This process's virtual size (VmSize in /proc/self/status).
fn virtual_size() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmSize:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

fn fmt_limit(limit: Option<u64>, fmt_value: impl Fn(u64) -> String) -> String {
    limit.map_or_else(|| "unlimited".to_owned(), fmt_value)
}

fn fmt_bytes(bytes: u64) -> String {
    const KIB: u64 = 1024;
    const MIB: u64 = 1024 * KIB;
    match bytes {
        b if b >= MIB && b % MIB == 0 => format!("{} MiB", b / MIB),
        b if b >= MIB => format!("{:.1} MiB", b as f64 / MIB as f64),
        b if b >= KIB && b % KIB == 0 => format!("{} KiB", b / KIB),
        b => format!("{b} bytes"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report_with(scheduling: Outcome) -> RtReport {
        RtReport {
            scheduling,
            affinity: Outcome::Applied("pinned to CPU 1 (of 2 online)".into()),
            memory_lock: Outcome::Failed("mlockall failed: Cannot allocate memory".into()),
            dma_latency: Outcome::NotRequested,
        }
    }

    #[test]
    fn display_has_one_aligned_line_per_item() {
        let text = report_with(Outcome::Applied("SCHED_FIFO priority 80".into())).to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            [
                "  scheduling   SCHED_FIFO priority 80: applied",
                "  affinity     pinned to CPU 1 (of 2 online): applied",
                "  memory lock  mlockall failed: Cannot allocate memory",
                "  dma latency  not requested",
            ]
        );
    }

    #[test]
    fn failures_name_the_item() {
        let report = report_with(Outcome::Failed("no".into()));
        assert!(!report.all_applied());
        assert_eq!(
            report.failures(),
            [
                ("scheduling", "no"),
                ("memory lock", "mlockall failed: Cannot allocate memory")
            ]
        );
    }

    #[test]
    fn bytes_format_readably() {
        assert_eq!(fmt_bytes(8 * 1024 * 1024), "8 MiB");
        assert_eq!(fmt_bytes(64 * 1024), "64 KiB");
        assert_eq!(fmt_bytes(71_208 * 1024), "69.5 MiB");
        assert_eq!(fmt_bytes(1000), "1000 bytes");
        assert_eq!(fmt_limit(None, fmt_bytes), "unlimited");
    }

    #[test]
    fn out_of_range_priorities_fail_without_a_syscall() {
        for priority in [0, 100, 255] {
            match set_fifo(priority) {
                Outcome::Failed(why) => assert!(why.contains("1..=99"), "{why}"),
                other => panic!("priority {priority}: {other:?}"),
            }
        }
    }
}
