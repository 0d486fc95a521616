//! TimingHistograms::record makes no heap allocation, measured with a counting global allocator.
//!
//! This is its own test binary because it replaces the global allocator. The counter is
//! thread-local, so allocations by the test harness or by other tests running in parallel
//! threads cannot be mistaken for ours.

use nerve_alloc_count::CountingAllocator;
use std::hint::black_box;

use nerve_supervisor::histograms::TimingHistograms;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations_in(f: impl FnOnce()) -> u64 {
    nerve_alloc_count::allocations_in(f).1
}

#[test]
fn the_counter_sees_allocations() {
    // Without this, a broken counter would make the real test pass vacuously.
    let n = allocations_in(|| {
        black_box(vec![1u8; 64]);
    });
    assert_eq!(n, 1);
}

#[test]
fn record_never_allocates() {
    let names = [
        "wake_latency",
        "cycle_period",
        "roundtrip",
        "controller_compute",
    ];
    let mut hists = TimingHistograms::new(&names);

    // Cheap pseudo-random values over the whole u64 range, so every bucket region is hit,
    // mixed with the edge cases: 0, the top of the range, just above it, and u64::MAX.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let n = allocations_in(|| {
        for i in 0..100_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let value = match i % 8 {
                0 => 0,
                1 => 10_000_000_000,
                2 => 10_000_000_001,
                3 => u64::MAX,
                4 => x,             // almost always far above 10 s
                _ => x >> (x % 64), // spread over every magnitude
            };
            // Index 4 is out of range and must be ignored, not allocate or panic.
            hists.record(black_box((i % 5) as usize), black_box(value));
        }
    });
    assert_eq!(n, 0, "record() allocated {n} times");

    // Ending an interval on the loop thread is a swap, not a copy.
    let mut spare = hists.spare_intervals();
    let swapped = allocations_in(|| hists.swap_intervals(&mut spare));
    assert_eq!(swapped, 0);

    let summary = hists.summary();
    let total: u64 = summary.values().map(|s| s.count).sum();
    assert_eq!(total, 80_000, "every in-range record was counted");
    assert!(hists.saturated(3) > 0);
}
