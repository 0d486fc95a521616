//! The counter a process reports its cycles' allocations with.

use nerve_alloc_count::{AllocationCounter, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn a_loop_shorter_than_the_warm_up_has_no_count() {
    let counter = AllocationCounter::new();
    let _ = std::hint::black_box(vec![0u8; 16]);
    assert_eq!(counter.count(), None);
}

#[test]
fn starting_again_does_not_re_arm_it() {
    let mut counter = AllocationCounter::new();
    for cycle in 0..20 {
        if cycle >= 10 {
            counter.start();
        }
        if cycle == 15 {
            let _ = std::hint::black_box(vec![0u8; 16]);
        }
    }
    assert_eq!(
        counter.count(),
        Some(1),
        "the allocation at cycle 15 is counted"
    );
}
