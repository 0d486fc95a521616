//! Spawning real-time threads with small, explicit stacks.

use std::io;
use std::thread::{self, JoinHandle};

/// A stack size that suits a control loop with no deep recursion: 256 KiB.
pub const DEFAULT_RT_STACK_BYTES: usize = 256 * 1024;

/// Spawns a named thread with an explicit `stack_bytes` stack.
///
/// Why explicit and small: after `mlockall(MCL_FUTURE)` every new mapping
/// is locked and faulted in *in full*, thread stacks included. The std default
/// is 2 MiB per thread (or whatever `RUST_MIN_STACK` says), which eats locked
/// RAM and, for non-root processes, the `RLIMIT_MEMLOCK` budget (8 MiB by
/// default), so spawning fails with ENOMEM/EAGAIN after a few threads. Locked
/// in full also means the stack never page-faults in the loop.
///
/// Size the stack for the worst-case depth of `f`: an overflow hits the guard
/// page and aborts the process. The size is rounded up to the page size and
/// the platform minimum. Linux shows only the first 15 bytes of `name`.
///
/// Returns `InvalidInput` if `name` contains a NUL byte (std would panic), or
/// the OS error if the thread cannot be created.
pub fn spawn_rt_thread<F, T>(name: &str, stack_bytes: usize, f: F) -> io::Result<JoinHandle<T>>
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
    thread::Builder::new()
        .name(name.to_owned())
        .stack_size(stack_bytes)
        .spawn(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_with_the_given_name() {
        let handle = spawn_rt_thread("rt-test", DEFAULT_RT_STACK_BYTES, || {
            thread::current().name().map(str::to_owned)
        })
        .expect("spawn");
        assert_eq!(handle.join().unwrap().as_deref(), Some("rt-test"));
    }

    #[test]
    fn nul_in_name_is_an_error_not_a_panic() {
        let err = spawn_rt_thread("bad\0name", DEFAULT_RT_STACK_BYTES, || ()).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    }
}
