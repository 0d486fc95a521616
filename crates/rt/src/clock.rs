//! CLOCK_MONOTONIC time, absolute sleeps and the periodic clock.

const NS_PER_SEC: u64 = 1_000_000_000;

/// Nanoseconds on `CLOCK_MONOTONIC`.
///
/// This is the kernel's monotonic clock, the same one every process on the
/// machine reads, so timestamps taken here can be compared with timestamps
/// taken in another process (unlike `std::time::Instant`, whose clock is an
/// unspecified implementation detail). One `clock_gettime` call, served by the
/// vDSO (no syscall), no allocation.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec. CLOCK_MONOTONIC always
    // exists on Linux, so the call cannot fail with a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    timespec_to_ns(&ts)
}

fn timespec_to_ns(ts: &libc::timespec) -> u64 {
    // CLOCK_MONOTONIC never goes negative, so the casts are lossless.
    ts.tv_sec as u64 * NS_PER_SEC + ts.tv_nsec as u64
}

fn ns_to_timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        // u64::MAX / 1e9 is about 1.8e10 seconds: fits a 64-bit time_t.
        tv_sec: (ns / NS_PER_SEC) as libc::time_t,
        tv_nsec: (ns % NS_PER_SEC) as libc::c_long,
    }
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns`.
///
/// Absolute time, so a signal (EINTR) just means "sleep again to the same
/// instant": no drift accumulates, and a deadline already in the past returns
/// at once. One `clock_nanosleep` syscall unless a signal interrupts it.
pub(crate) fn sleep_until_ns(deadline_ns: u64) {
    let ts = ns_to_timespec(deadline_ns);
    loop {
        // SAFETY: `ts` is a valid normalised timespec; the remaining-time
        // pointer may be null (and is ignored for TIMER_ABSTIME anyway).
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        // clock_nanosleep returns the error number instead of setting errno.
        // Only EINTR is possible here (EINVAL needs a malformed timespec).
        if rc != libc::EINTR {
            return;
        }
    }
}

/// An absolute-time periodic clock, as in cyclictest: tick `k` is due at
/// `start_ns + k * period_ns` on `CLOCK_MONOTONIC`.
///
/// Because wake-ups are absolute, time spent working in a cycle never shifts
/// later ticks (a relative `sleep(period)` would drift by the work time plus
/// the wake-up latency every cycle).
///
/// Overruns are never hidden: if the caller is late, [`wait`](Self::wait)
/// returns immediately for each missed tick in turn, so the caller can count
/// misses from `Wake::tick` / `Wake::latency_ns`. Call
/// [`skip_to_now`](Self::skip_to_now) to drop the backlog instead.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PeriodicClock {
    period_ns: u64,
    tick: u64,
    scheduled_ns: u64,
}

impl PeriodicClock {
    /// Clock whose tick 0 is due at `start_ns` (CLOCK_MONOTONIC ns).
    ///
    /// # Panics
    ///
    /// If `period_ns` is 0 (a programming error: there is no next tick).
    pub fn new(start_ns: u64, period_ns: u64) -> Self {
        assert!(period_ns > 0, "PeriodicClock period must be > 0 ns");
        Self {
            period_ns,
            tick: 0,
            scheduled_ns: start_ns,
        }
    }

    /// Clock whose first tick (tick 0) is due one period from now.
    ///
    /// # Panics
    ///
    /// If `period_ns` is 0.
    pub fn starting_now(period_ns: u64) -> Self {
        Self::new(now_ns().saturating_add(period_ns), period_ns)
    }

    /// Index of the next tick `wait` will wait for.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Scheduled time (CLOCK_MONOTONIC ns) of the next tick.
    pub fn scheduled_ns(&self) -> u64 {
        self.scheduled_ns
    }

    /// The period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sleeps until the next tick is due, then advances to the tick after it.
    ///
    /// Exactly one `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` syscall
    /// (retried only on EINTR) and one vDSO clock read; no allocation. When the
    /// tick is already due the kernel returns at once, which is how a missed
    /// tick is delivered immediately.
    pub fn wait(&mut self) -> Wake {
        sleep_until_ns(self.scheduled_ns);
        let wake = Wake {
            tick: self.tick,
            scheduled_ns: self.scheduled_ns,
            woke_ns: now_ns(),
        };
        self.advance(1);
        wake
    }

    /// Drops every tick that is already due, so the next `wait` sleeps until
    /// the first tick strictly in the future. Returns how many ticks were
    /// skipped (0 if the next tick is still in the future).
    pub fn skip_to_now(&mut self) -> u64 {
        let now = now_ns();
        if self.scheduled_ns > now {
            return 0;
        }
        let skipped = (now - self.scheduled_ns) / self.period_ns + 1;
        self.advance(skipped);
        skipped
    }

    fn advance(&mut self, ticks: u64) {
        self.tick += ticks;
        self.scheduled_ns = self
            .scheduled_ns
            .saturating_add(ticks.saturating_mul(self.period_ns));
    }
}

/// One wake-up of a [`PeriodicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// Index of the tick that was waited for.
    pub tick: u64,
    /// When that tick was due (CLOCK_MONOTONIC ns).
    pub scheduled_ns: u64,
    /// `now_ns()` read right after waking.
    pub woke_ns: u64,
}

impl Wake {
    /// Wake-up latency: `woke_ns - scheduled_ns`. Saturates at 0, which
    /// cannot happen for an absolute sleep but costs nothing to guard.
    pub fn latency_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.scheduled_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timespec_round_trips() {
        for ns in [0, 1, 999_999_999, 1_000_000_000, 123_456_789_012_345] {
            assert_eq!(timespec_to_ns(&ns_to_timespec(ns)), ns);
        }
        let ts = ns_to_timespec(3_000_000_007);
        assert_eq!((ts.tv_sec, ts.tv_nsec), (3, 7));
    }

    #[test]
    fn now_is_monotonic() {
        let a = now_ns();
        let b = now_ns();
        assert!(b >= a);
    }

    #[test]
    fn new_schedules_tick_zero_at_start() {
        let clock = PeriodicClock::new(5_000, 1_000);
        assert_eq!(
            (clock.tick(), clock.scheduled_ns(), clock.period_ns()),
            (0, 5_000, 1_000)
        );
    }

    #[test]
    fn advance_keeps_the_absolute_grid() {
        let mut clock = PeriodicClock::new(5_000, 1_000);
        clock.advance(3);
        assert_eq!((clock.tick(), clock.scheduled_ns()), (3, 8_000));
    }

    #[test]
    #[should_panic(expected = "period must be > 0")]
    fn zero_period_is_rejected() {
        let _ = PeriodicClock::new(0, 0);
    }

    #[test]
    fn latency_saturates() {
        let early = Wake {
            tick: 0,
            scheduled_ns: 10,
            woke_ns: 5,
        };
        assert_eq!(early.latency_ns(), 0);
        let late = Wake {
            woke_ns: 25,
            ..early
        };
        assert_eq!(late.latency_ns(), 15);
    }
}
