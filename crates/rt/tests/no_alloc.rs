//! The cycle-path functions make no heap allocation. Own test binary because
//! it installs a counting global allocator; the counter is thread-local so
//! tests running in parallel threads don't disturb each other.

use nerve_alloc_count::CountingAllocator;
use std::hint::black_box;

use nerve_rt::{PeriodicClock, WaitStrategy, now_ns};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations_in(f: impl FnOnce()) -> u64 {
    nerve_alloc_count::allocations_in(f).1
}

const MS: u64 = 1_000_000;

#[test]
fn the_counter_sees_allocations() {
    assert!(allocations_in(|| drop(black_box(vec![1u8; 16]))) >= 1);
}

#[test]
fn now_ns_does_not_allocate() {
    let n = allocations_in(|| {
        for _ in 0..1_000 {
            black_box(now_ns());
        }
    });
    assert_eq!(n, 0);
}

#[test]
fn periodic_clock_wait_does_not_allocate() {
    let mut on_time = PeriodicClock::starting_now(MS);
    let mut late = PeriodicClock::new(now_ns() - 100 * MS, MS);
    let n = allocations_in(|| {
        for _ in 0..20 {
            black_box(on_time.wait().latency_ns()); // sleeping path
        }
        for _ in 0..5 {
            black_box(late.wait()); // overrun path: returns at once
        }
        black_box(late.skip_to_now());
        black_box(late.wait());
    });
    assert_eq!(n, 0);
}

#[test]
fn wait_until_does_not_allocate_for_any_strategy() {
    let strategies = [
        WaitStrategy::Spin,
        WaitStrategy::Yield,
        WaitStrategy::Sleep { poll_ns: MS },
    ];
    for strategy in strategies {
        let n = allocations_in(|| {
            // Timeout path.
            let timed_out: Option<u32> = strategy.wait_until(now_ns() + 5 * MS, || None);
            black_box(timed_out);
            // Success path after a few polls.
            let mut polls = 0u32;
            let found = strategy.wait_until(now_ns() + 60_000 * MS, || {
                polls += 1;
                (polls == 5).then_some(polls)
            });
            black_box(found);
        });
        assert_eq!(n, 0, "{strategy:?} allocated");
    }
}
