//! Behaviour of the wait strategies: timeouts only after the deadline, a final
//! poll at the deadline, and an immediate return once `poll` yields a value.

use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nerve_rt::{WaitStrategy, now_ns};

const MS: u64 = 1_000_000;

const STRATEGIES: [WaitStrategy; 4] = [
    WaitStrategy::Spin,
    WaitStrategy::Yield,
    WaitStrategy::Sleep { poll_ns: MS },
    // Longer than the timeouts below: the sleep must be cut at the deadline.
    WaitStrategy::Sleep { poll_ns: 200 * MS },
];

#[test]
fn times_out_only_after_the_deadline_with_a_final_poll_there() {
    for strategy in STRATEGIES {
        let deadline = now_ns() + 20 * MS;
        let polls = Cell::new(0u32);
        let last_poll_ns = Cell::new(0);
        let result: Option<()> = strategy.wait_until(deadline, || {
            polls.set(polls.get() + 1);
            last_poll_ns.set(now_ns());
            None
        });
        assert_eq!(result, None, "{strategy:?}");
        assert!(now_ns() >= deadline, "{strategy:?} gave up early");
        assert!(
            last_poll_ns.get() >= deadline,
            "{strategy:?}: last poll before the deadline"
        );
        assert!(
            polls.get() >= 2,
            "{strategy:?} polled {} times",
            polls.get()
        );
    }
}

#[test]
fn returns_as_soon_as_poll_does() {
    for strategy in STRATEGIES {
        let deadline = now_ns() + 60_000 * MS;
        let polls = Cell::new(0u32);
        let result = strategy.wait_until(deadline, || {
            polls.set(polls.get() + 1);
            (polls.get() == 3).then_some("ready")
        });
        assert_eq!(result, Some("ready"), "{strategy:?}");
        assert_eq!(polls.get(), 3, "{strategy:?} polled again after Some");
        assert!(now_ns() < deadline, "{strategy:?} waited for the deadline");
    }
}

#[test]
fn polls_once_even_when_the_deadline_has_passed() {
    for strategy in STRATEGIES {
        let past = now_ns() - 1;
        let polls = Cell::new(0u32);
        let none: Option<()> = strategy.wait_until(past, || {
            polls.set(polls.get() + 1);
            None
        });
        assert_eq!((none, polls.get()), (None, 1), "{strategy:?}");
        assert_eq!(strategy.wait_until(0, || Some(7)), Some(7), "{strategy:?}");
    }
}

#[test]
fn sees_a_value_published_by_another_thread() {
    for strategy in STRATEGIES {
        let flag = Arc::new(AtomicBool::new(false));
        let publisher = {
            let flag = Arc::clone(&flag);
            std::thread::spawn(move || {
                std::thread::sleep(std::time::Duration::from_millis(5));
                flag.store(true, Ordering::Release);
            })
        };
        let deadline = now_ns() + 60_000 * MS;
        let seen = strategy.wait_until(deadline, || flag.load(Ordering::Acquire).then_some(()));
        publisher.join().unwrap();
        assert_eq!(seen, Some(()), "{strategy:?}");
    }
}
