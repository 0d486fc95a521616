//! Real-time plumbing for nerve's control loops.
//!
//! Four pieces, each usable on its own:
//!
//! * **Time**: [`now_ns`] reads `CLOCK_MONOTONIC` in nanoseconds. It is the
//!   one timebase shared by every process on the machine (timestamps cross
//!   IPC), read through the vDSO: no syscall, no allocation.
//! * **Set-up**: [`apply`] takes an [`RtRequest`] (SCHED_FIFO priority, set
//!   with the thread-priority crate, CPU pin, `mlockall`,
//!   `/dev/cpu_dma_latency`) and returns an [`RtReport`]
//!   plus an [`RtGuard`]. It never panics and never aborts half-way: each item
//!   ends up [`Outcome::Applied`], [`Outcome::NotRequested`] or
//!   [`Outcome::Failed`] with the errno text and what to change (rlimit,
//!   capability, container flag). The caller decides whether a failure is
//!   fatal (production) or a warning (simulation on a laptop).
//! * **Periodic clock**: [`PeriodicClock`] wakes at absolute times
//!   `start + k * period` with `clock_nanosleep(TIMER_ABSTIME)`, as cyclictest
//!   does, so work time and wake-up latency never turn into drift. Overruns are
//!   delivered, not hidden: a late caller gets every missed tick at once, with
//!   its index, and can drop the backlog with [`PeriodicClock::skip_to_now`].
//! * **Waiting for input**: [`WaitStrategy`] polls a closure until a deadline
//!   by spinning, sleeping or yielding, always checking once more at the
//!   deadline.
//! * **systemd**: [`notify`] speaks sd_notify (`READY=1`, `STATUS=`,
//!   `STOPPING=1`) and runs a watchdog thread that pings only while the loop's
//!   progress counter moves; the loop itself only stores atomics.
//! * **Can this machine run the cell?** [`probe::assess`] checks the kernel,
//!   cgroups, CPUs, limits and shared memory read-only and measures wake-up
//!   latency at the cell's priority and rate (`nerve doctor`).
//!
//! Everything meant for the cycle itself ([`now_ns`], [`PeriodicClock::wait`],
//! [`WaitStrategy::wait_until`]) makes no heap allocation; a test with a
//! counting global allocator checks this. [`apply`] and [`spawn_normal_thread`]
//! allocate and belong in set-up.
//!
//! # Scope of each setting
//!
//! | item          | applies to                                | lasts                     |
//! |---------------|-------------------------------------------|---------------------------|
//! | `priority`    | calling thread (inherited by new threads) | until changed             |
//! | `cpu`         | calling thread (inherited by new threads) | until changed             |
//! | `lock_memory` | whole process, including future mappings  | process lifetime          |
//! | `dma_latency` | whole machine                             | while the `RtGuard` lives |
//!
//! A nerve process runs its loop on its main thread: it calls [`apply`] with
//! the loop's priority and CPU, memory lock and latency request, and starts
//! every other thread (a recorder, a reporter) with [`spawn_normal_thread`],
//! which drops the new thread to normal scheduling (it would inherit
//! SCHED_FIFO) and gives it a small stack (`MCL_FUTURE` locks every stack in
//! full):
//!
//! ```no_run
//! use nerve_rt::{DEFAULT_STACK_BYTES, PeriodicClock, RtRequest, apply, spawn_normal_thread};
//!
//! let request = RtRequest { priority: Some(80), cpu: Some(1), lock_memory: true, dma_latency: true };
//! let (report, _guard) = apply(&request);
//! eprintln!("{report}");
//! let writer = spawn_normal_thread("writer", DEFAULT_STACK_BYTES, || {
//!     // ... file output, off the loop thread and below its priority
//! })?;
//! let mut clock = PeriodicClock::starting_now(1_000_000);
//! for _ in 0..1000 {
//!     let wake = clock.wait();
//!     // ... one control cycle; wake.latency_ns() feeds the jitter histogram
//! }
//! writer.join().unwrap();
//! # Ok::<(), std::io::Error>(())
//! ```
//!
//! Keep the guard in a named binding (`_guard`): `let (report, _) = ...` drops
//! it at once and releases the latency request.
//!
//! # Limits
//!
//! * Without a PREEMPT_RT kernel, SCHED_FIFO still waits behind
//!   non-preemptible kernel sections; expect worst cases of hundreds of
//!   microseconds where PREEMPT_RT gives tens.
//! * The kernel keeps about 5% of each CPU for normal tasks
//!   (`/proc/sys/kernel/sched_rt_runtime_us`, 950000 of 1000000: RT throttling,
//!   or the fair deadline server since Linux 6.12). A SCHED_FIFO
//!   [`WaitStrategy::Spin`] loop that never sleeps can therefore be preempted
//!   for up to 50 ms a second while SCHED_OTHER work waits on its CPU.
//! * SCHED_OTHER threads carry the default 50 us timer slack, so their
//!   [`PeriodicClock::wait`] wakes at least ~50 us late; SCHED_FIFO threads
//!   have no slack. Set `prctl(PR_SET_TIMERSLACK, 1)` if a non-RT thread needs
//!   tight wake-ups.
//! * Linux only.

mod clock;
pub mod notify;
pub mod probe;
mod setup;
mod thread;
mod wait;

pub use clock::{PeriodicClock, Wake, now_ns};
pub use setup::{Outcome, RtGuard, RtReport, RtRequest, apply};
pub use thread::{
    DEFAULT_STACK_BYTES, RECORDER_NICE, leave_cpus, set_own_nice, spawn_normal_thread,
};
pub use wait::WaitStrategy;
