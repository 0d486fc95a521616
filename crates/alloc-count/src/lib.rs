//! A global allocator that counts heap allocations per thread, for proving that a real-time
//! cycle makes none.
//!
//! Install it in a binary or a test binary with
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: nerve_alloc_count::CountingAllocator = nerve_alloc_count::CountingAllocator;
//! ```
//!
//! and read [`allocations`] before and after the code under test. The counter is
//! thread-local, so other threads (a test harness, a recorder thread) never disturb a count;
//! counting is one thread-local increment, cheap enough to leave on in the shipped binary.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    // const-initialised and without a destructor: touching it from inside the allocator can
    // neither allocate nor recurse.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_one() {
    // try_with: the allocator also runs while a thread's locals are being torn down.
    let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
}

/// The system allocator, counting every allocation and reallocation of the calling thread.
pub struct CountingAllocator;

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

/// Allocations the calling thread has made so far (0 unless `CountingAllocator` is the
/// global allocator).
pub fn allocations() -> u64 {
    ALLOCATIONS.try_with(|a| a.get()).unwrap_or(0)
}

/// Runs `f` and returns its result with the allocations it made on this thread.
pub fn allocations_in<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = allocations();
    let value = f();
    (value, allocations() - before)
}

/// Counts a loop thread's allocations from a start point to "now", for a process to report
/// how many its cycles made: `start` arms it once (later calls do nothing, so calling it
/// every cycle past the warm-up cannot re-arm it), `count` reads it, `None` if the loop
/// ended before it was armed (a run shorter than the warm-up has no count, not zero).
#[derive(Debug, Clone, Copy, Default)]
pub struct AllocationCounter {
    from: Option<u64>,
}

impl AllocationCounter {
    pub const fn new() -> Self {
        Self { from: None }
    }

    /// Starts counting, if not already started.
    pub fn start(&mut self) {
        if self.from.is_none() {
            self.from = Some(allocations());
        }
    }

    /// Allocations on this thread since `start`.
    pub fn count(&self) -> Option<u64> {
        self.from.map(|from| allocations() - from)
    }
}
