//! Spawning the threads that are not the loop: normal scheduling, small explicit stacks.

use std::io;
use std::thread::JoinHandle;

use thread_priority::{
    NormalThreadSchedulePolicy, ThreadBuilder, ThreadPriority, ThreadPriorityOsValue,
    ThreadSchedulePolicy,
};

/// A stack size for a helper thread with no deep recursion: 256 KiB.
pub const DEFAULT_STACK_BYTES: usize = 256 * 1024;

/// Spawns a named helper thread (a recorder, a reporter, a watchdog) under normal
/// scheduling (SCHED_OTHER, nice 0) with an explicit `stack_bytes` stack.
///
/// Why normal scheduling: a thread inherits its creator's policy, so one spawned by a
/// SCHED_FIFO loop thread would otherwise compete with the loop at real-time priority.
/// Why a small explicit stack: after `mlockall(MCL_FUTURE)` every new mapping is locked and
/// faulted in in full, thread stacks included; the std default of 2 MiB per thread eats
/// locked RAM and, for non-root processes, the 8 MiB `RLIMIT_MEMLOCK` budget.
///
/// Dropping to normal scheduling cannot be refused (it lowers the priority); if it were,
/// the thread says so on stderr and runs anyway. Returns `InvalidInput` for a name with a
/// NUL byte, or the OS error if the thread cannot be created.
pub fn spawn_normal_thread<F, T>(name: &str, stack_bytes: usize, f: F) -> io::Result<JoinHandle<T>>
where
    F: FnOnce() -> T + Send + 'static,
    T: Send + 'static,
{
    if name.contains('\0') {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("thread name {name:?} contains a NUL byte"),
        ));
    }
    let label = name.to_owned();
    ThreadBuilder::default()
        .name(name)
        .stack_size(stack_bytes)
        .policy(ThreadSchedulePolicy::Normal(
            NormalThreadSchedulePolicy::Other,
        ))
        .priority(ThreadPriority::Os(ThreadPriorityOsValue::default()))
        .spawn(move |scheduled| {
            if let Err(e) = scheduled {
                eprintln!("thread {label}: could not drop to normal scheduling: {e}");
            }
            f()
        })
}

/// Moves the calling thread off `cpus` (the CPUs its process pinned its loop to) onto every
/// other online CPU, so that a helper thread a pinned loop thread spawned (and which
/// inherited its pinning) never waits for the loop's CPU nor takes it. With no CPU left
/// (every online CPU pinned) it may run anywhere. Returns the CPUs it now runs on, or the
/// error of `sched_setaffinity`.
pub fn leave_cpus(cpus: &[usize]) -> io::Result<Vec<usize>> {
    use nix::sched::{CpuSet, sched_setaffinity};
    use nix::unistd::Pid;
    // SAFETY: sysconf reads a value.
    let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
    let mut free: Vec<usize> = (0..online.min(CpuSet::count()))
        .filter(|c| !cpus.contains(c))
        .collect();
    if free.is_empty() {
        free = (0..online.min(CpuSet::count())).collect();
    }
    let mut set = CpuSet::new();
    for &c in &free {
        set.set(c).map_err(io::Error::from)?;
    }
    sched_setaffinity(Pid::from_raw(0), &set).map_err(io::Error::from)?;
    Ok(free)
}

/// The nice value for a helper whose falling behind loses data (a recorder): ahead of every
/// ordinary process on the machine (nice 0 weighs a tenth of it under CFS), still below every
/// real-time thread.
pub const RECORDER_NICE: i32 = -10;

/// Sets the calling thread's nice value (`setpriority(PRIO_PROCESS, gettid(), nice)`, which
/// on Linux acts on the one thread). A negative value needs CAP_SYS_NICE or a RLIMIT_NICE
/// that allows it, as SCHED_FIFO does; returns the OS error otherwise.
pub fn set_own_nice(nice: i32) -> io::Result<()> {
    // SAFETY: gettid takes no arguments; setpriority reads its three integers.
    let r = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice)
    };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_with_the_given_name() {
        let handle = spawn_normal_thread("helper-test", DEFAULT_STACK_BYTES, || {
            std::thread::current().name().map(str::to_owned)
        })
        .expect("spawn");
        assert_eq!(handle.join().unwrap().as_deref(), Some("helper-test"));
    }

    #[test]
    fn a_helper_leaves_the_loops_cpu() {
        let handle = spawn_normal_thread("leave-test", DEFAULT_STACK_BYTES, || {
            let now = leave_cpus(&[0]).expect("sched_setaffinity");
            let set = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)).unwrap();
            (now, set.is_set(0).unwrap())
        })
        .expect("spawn");
        let (now, on_zero) = handle.join().unwrap();
        // SAFETY: sysconf reads a value.
        let cpus = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) } as usize;
        if cpus > 1 {
            assert!(!now.contains(&0) && !on_zero, "{now:?}");
            assert_eq!(now.len(), cpus - 1, "{now:?}");
        } else {
            assert_eq!(now, [0]);
        }
    }

    #[test]
    fn a_helper_sets_its_own_nice_and_no_other_threads() {
        let own = || unsafe {
            libc::getpriority(
                libc::PRIO_PROCESS,
                libc::syscall(libc::SYS_gettid) as libc::id_t,
            )
        };
        let before = own();
        // Raising the value (lowering the priority) is always allowed.
        let handle = spawn_normal_thread("nice-test", DEFAULT_STACK_BYTES, move || {
            set_own_nice(before + 5).map(|()| own())
        })
        .expect("spawn");
        assert_eq!(handle.join().unwrap().unwrap(), before + 5);
        assert_eq!(own(), before, "the spawning thread keeps its nice value");
    }

    #[test]
    fn nul_in_name_is_an_error_not_a_panic() {
        let err = spawn_normal_thread("bad\0name", DEFAULT_STACK_BYTES, || ()).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    }
}
