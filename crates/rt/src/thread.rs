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
    fn nul_in_name_is_an_error_not_a_panic() {
        let err = spawn_normal_thread("bad\0name", DEFAULT_STACK_BYTES, || ()).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    }
}
