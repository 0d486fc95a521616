//! Behaviour of the absolute-time periodic clock. No timing maxima: the CI
//! machine is a noisy 2-vCPU VM, so only lower bounds and ordering are checked.

use nerve_rt::{PeriodicClock, now_ns};

const MS: u64 = 1_000_000;

#[test]
fn ticks_are_consecutive_on_the_absolute_grid_and_never_early() {
    let t0 = now_ns();
    let mut clock = PeriodicClock::starting_now(MS);
    let first_ns = clock.scheduled_ns();
    assert!(first_ns >= t0 + MS, "first tick is one period from now");

    let mut last = None;
    for i in 0..50 {
        assert_eq!(clock.tick(), i);
        let wake = clock.wait();
        assert_eq!(wake.tick, i);
        assert_eq!(wake.scheduled_ns, first_ns + i * MS);
        assert!(wake.woke_ns >= wake.scheduled_ns, "woke early: {wake:?}");
        assert_eq!(wake.latency_ns(), wake.woke_ns - wake.scheduled_ns);
        last = Some(wake);
    }
    let elapsed = last.unwrap().woke_ns - t0;
    assert!(
        elapsed >= 49 * MS,
        "50 ticks of 1 ms took only {elapsed} ns"
    );
    assert_eq!(
        (clock.tick(), clock.scheduled_ns()),
        (50, first_ns + 50 * MS)
    );
}

#[test]
fn missed_ticks_are_delivered_one_by_one_not_skipped() {
    let period = 10 * MS;
    let start = now_ns() - 3 * period;
    let mut clock = PeriodicClock::new(start, period);
    let wakes: Vec<_> = (0..4).map(|_| clock.wait()).collect();
    for (i, wake) in wakes.iter().enumerate() {
        assert_eq!(wake.tick, i as u64);
        assert_eq!(wake.scheduled_ns, start + i as u64 * period);
        assert!(wake.woke_ns >= wake.scheduled_ns);
    }
    assert!(
        wakes[0].latency_ns() >= 3 * period,
        "tick 0 was three periods late: {:?}",
        wakes[0]
    );
}

#[test]
fn skip_to_now_jumps_to_the_first_future_tick_and_counts() {
    let period = 100 * MS;
    let start = now_ns() - 35 * period / 10; // ticks 0..=3 are already due
    let mut clock = PeriodicClock::new(start, period);

    let before = now_ns();
    let skipped = clock.skip_to_now();
    let after = now_ns();

    // The call read the clock at some instant in [before, after]; the count
    // must match that instant (exactly 4 unless the VM stalled for 50 ms).
    let due_at = |t: u64| (t - start) / period + 1;
    assert!(
        (due_at(before)..=due_at(after)).contains(&skipped),
        "skipped {skipped}"
    );
    assert!(skipped >= 4);
    assert_eq!(clock.tick(), skipped);
    assert_eq!(clock.scheduled_ns(), start + skipped * period);
    assert!(clock.scheduled_ns() > before, "next tick is in the future");
    assert!(
        clock.scheduled_ns() - period <= after,
        "no future tick was skipped"
    );

    let wake = clock.wait();
    assert_eq!(wake.tick, skipped, "waiting continues from the new tick");
    assert!(wake.woke_ns >= wake.scheduled_ns);
}

#[test]
fn skip_to_now_skips_nothing_when_on_time() {
    let mut clock = PeriodicClock::starting_now(10_000 * MS);
    let scheduled = clock.scheduled_ns();
    assert_eq!(clock.skip_to_now(), 0);
    assert_eq!((clock.tick(), clock.scheduled_ns()), (0, scheduled));
}

#[test]
fn now_ns_is_clock_monotonic() {
    // Cross-process comparisons rely on this being CLOCK_MONOTONIC exactly.
    let a = now_ns();
    let ts = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).unwrap();
    let b = now_ns();
    let mid = ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64;
    assert!(a <= mid && mid <= b, "{a} <= {mid} <= {b}");
}
