//! Strategies for polling an input until a deadline.

use crate::clock::{now_ns, sleep_until_ns};

/// How to pass the time between polls in [`WaitStrategy::wait_until`].
///
/// * `Spin`: lowest latency, burns a whole CPU. Only for a thread that owns an
///   isolated core. A SCHED_FIFO spinner starves everything else on its CPU
///   (until RT throttling, `sched_rt_runtime_us`, steps in).
/// * `Sleep { poll_ns }`: sleeps `poll_ns` between polls, so reaction time is
///   up to `poll_ns` plus the wake-up latency, and the CPU is free meanwhile.
/// * `Yield`: `sched_yield` between polls. Under SCHED_OTHER this is nearly a
///   spin. Under SCHED_FIFO it only gives way to threads of the *same*
///   priority, so it does not help lower-priority threads either.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Busy loop with `core::hint::spin_loop()`.
    Spin,
    /// Sleep `poll_ns` between polls, never past the deadline.
    Sleep {
        /// Time between polls, in nanoseconds.
        poll_ns: u64,
    },
    /// `sched_yield()` between polls.
    Yield,
}

impl WaitStrategy {
    /// Calls `poll` until it returns `Some` or `deadline_ns` (CLOCK_MONOTONIC)
    /// passes; `None` on timeout.
    ///
    /// `poll` always runs at least once (even when the deadline has already
    /// passed), and once more at or after the deadline before giving up. So a
    /// value that shows up during the last sleep is still caught, and `None`
    /// only ever comes back after the deadline. No allocation.
    pub fn wait_until<T>(
        &self,
        deadline_ns: u64,
        mut poll: impl FnMut() -> Option<T>,
    ) -> Option<T> {
        loop {
            // Read the clock *before* polling: if this poll started at or
            // after the deadline, it was the final poll.
            let now = now_ns();
            if let Some(value) = poll() {
                return Some(value);
            }
            if now >= deadline_ns {
                return None;
            }
            self.pause(now, deadline_ns);
        }
    }

    fn pause(&self, now_ns: u64, deadline_ns: u64) {
        match *self {
            WaitStrategy::Spin => core::hint::spin_loop(),
            WaitStrategy::Sleep { poll_ns } => {
                sleep_until_ns(sleep_target(now_ns, poll_ns, deadline_ns));
            }
            WaitStrategy::Yield => {
                // SAFETY: no arguments; always succeeds on Linux.
                unsafe { libc::sched_yield() };
            }
        }
    }
}

/// Wake-up time for one `Sleep` pause: `poll_ns` after `now_ns`, clamped to
/// the deadline. It is an absolute time rather than a relative sleep so that a
/// preemption between the clock read and the syscall cannot carry the sleep
/// past the deadline.
fn sleep_target(now_ns: u64, poll_ns: u64, deadline_ns: u64) -> u64 {
    now_ns.saturating_add(poll_ns).min(deadline_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_never_targets_past_the_deadline() {
        assert_eq!(sleep_target(100, 10, 1_000), 110);
        assert_eq!(sleep_target(100, 10_000, 1_000), 1_000);
        assert_eq!(sleep_target(u64::MAX - 1, 10, u64::MAX), u64::MAX);
    }

    #[test]
    fn zero_poll_interval_sleeps_to_now() {
        assert_eq!(sleep_target(100, 0, 1_000), 100);
    }
}
