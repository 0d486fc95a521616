//! TimingHistograms::record makes no heap allocation, measured with a counting global allocator.
//!
//! This is its own test binary because it replaces the global allocator. The counter is
//! thread-local, so allocations by the test harness or by other tests running in parallel
//! threads cannot be mistaken for ours.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::hint::black_box;

use nerve_supervisor::histograms::TimingHistograms;

struct CountingAllocator;

thread_local! {
    // `const` initialisation with a Copy type needs no lazy setup and no destructor, so using
    // it from inside the allocator cannot itself allocate or recurse.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_one() {
    // try_with: the thread-local may already be gone while a thread is being torn down.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

// SAFETY: every method forwards to the system allocator unchanged; counting has no effect on
// the memory handed out.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: the caller upholds GlobalAlloc::alloc's contract, which System shares.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: as for alloc.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: as for alloc; `ptr` came from this allocator, i.e. from System.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from System.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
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

    let summary = hists.summary();
    let total: u64 = summary.values().map(|s| s.count).sum();
    assert_eq!(total, 80_000, "every in-range record was counted");
    assert!(hists.saturated(3) > 0);
}
