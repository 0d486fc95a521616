//! `apply()` in this process. Everything per-thread runs in a spawned thread so
//! the test harness threads are never left pinned or SCHED_FIFO. mlockall is
//! process-wide and is tested in a child process (tests/child_process.rs).

use nerve_rt::{Outcome, RtRequest, apply};
use nix::sched::sched_getaffinity;
use nix::unistd::{Pid, Uid};

fn in_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::spawn(f).join().expect("test thread panicked")
}

fn online_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) as usize }
}

#[test]
fn nothing_requested_reports_not_requested_everywhere() {
    let (report, guard) = apply(&RtRequest::default());
    for outcome in [
        &report.scheduling,
        &report.affinity,
        &report.memory_lock,
        &report.dma_latency,
    ] {
        assert_eq!(outcome, &Outcome::NotRequested);
    }
    assert!(report.all_applied());
    assert!(report.failures().is_empty());
    assert!(!guard.holds_dma_latency());
    let text = report.to_string();
    assert_eq!(text.lines().count(), 4, "{text}");
    assert!(text.lines().all(|l| l.ends_with("not requested")), "{text}");
}

#[test]
fn nonexistent_cpu_fails_and_names_the_cpu_count() {
    let req = RtRequest {
        cpu: Some(10_000),
        ..Default::default()
    };
    let report = in_thread(move || apply(&req).0);
    let count = format!("online CPU count is {}", online_cpus());
    match &report.affinity {
        Outcome::Failed(why) => {
            assert!(why.contains("CPU 10000") && why.contains(&count), "{why}")
        }
        other => panic!("expected Failed, got {other:?}"),
    }
    assert!(!report.all_applied());
    assert_eq!(report.failures().len(), 1);
    assert_eq!(report.failures()[0].0, "affinity");
    println!("{report}");
}

#[test]
fn pinning_to_an_allowed_cpu_applies() {
    let allowed = sched_getaffinity(Pid::from_raw(0)).unwrap();
    let cpu = (0..online_cpus())
        .rev()
        .find(|&c| allowed.is_set(c).unwrap_or(false))
        .expect("some CPU is allowed");
    let (report, mask) = in_thread(move || {
        let (report, _guard) = apply(&RtRequest {
            cpu: Some(cpu),
            ..Default::default()
        });
        (report, sched_getaffinity(Pid::from_raw(0)).unwrap())
    });
    assert!(
        matches!(&report.affinity, Outcome::Applied(what) if what.contains(&format!("CPU {cpu}"))),
        "{report}"
    );
    let pinned: Vec<usize> = (0..online_cpus())
        .filter(|&c| mask.is_set(c).unwrap())
        .collect();
    assert_eq!(pinned, [cpu]);
}

#[test]
fn fifo_priority_10_applies_as_root() {
    let req = RtRequest {
        priority: Some(10),
        ..Default::default()
    };
    let (report, policy) = in_thread(move || {
        let (report, _guard) = apply(&req);
        (report, current_policy())
    });
    println!("{report}");
    if !nerve_testkit::precondition(Uid::effective().is_root(), "root, for SCHED_FIFO") {
        return;
    }
    assert_eq!(
        report.scheduling,
        Outcome::Applied("SCHED_FIFO priority 10".into()),
        "{report}"
    );
    assert_eq!(policy, (libc::SCHED_FIFO, 10));
    assert!(report.all_applied());
}

#[test]
fn a_helper_thread_spawned_by_a_fifo_thread_runs_under_normal_scheduling() {
    if !nerve_testkit::precondition(Uid::effective().is_root(), "root, for SCHED_FIFO") {
        return;
    }
    let (parent, child) = in_thread(|| {
        let (report, _guard) = apply(&RtRequest {
            priority: Some(10),
            ..Default::default()
        });
        assert!(report.all_applied(), "{report}");
        let helper = nerve_rt::spawn_normal_thread("helper", nerve_rt::DEFAULT_STACK_BYTES, || {
            current_policy()
        })
        .unwrap();
        (current_policy(), helper.join().unwrap())
    });
    assert_eq!(parent, (libc::SCHED_FIFO, 10));
    assert_eq!(
        child,
        (libc::SCHED_OTHER, 0),
        "it would inherit FIFO 10 otherwise"
    );
}

#[test]
fn out_of_range_priority_fails() {
    let report = in_thread(|| {
        apply(&RtRequest {
            priority: Some(0),
            ..Default::default()
        })
        .0
    });
    assert!(
        matches!(&report.scheduling, Outcome::Failed(why) if why.contains("1..=99")),
        "{report}"
    );
}

#[test]
fn dma_latency_is_held_by_the_guard() {
    let (report, guard) = apply(&RtRequest {
        dma_latency: true,
        ..Default::default()
    });
    println!("{report}");
    let present = std::path::Path::new("/dev/cpu_dma_latency").exists();
    if !nerve_testkit::precondition(
        present && Uid::effective().is_root(),
        "root and /dev/cpu_dma_latency",
    ) {
        return;
    }
    match (&report.dma_latency, present && Uid::effective().is_root()) {
        (Outcome::Applied(_), _) => assert!(guard.holds_dma_latency()),
        (Outcome::Failed(why), false) => {
            assert!(!guard.holds_dma_latency());
            assert!(why.contains("/dev/cpu_dma_latency"), "{why}");
        }
        (other, _) => panic!("expected Applied (root, device present) or Failed: {other:?}"),
    }
    drop(guard);
}

/// (policy, priority) of the calling thread.
fn current_policy() -> (i32, i32) {
    let mut policy = 0;
    // SAFETY: zeroed is a valid sched_param; pointers are valid.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    assert_eq!(rc, 0);
    (policy, param.sched_priority)
}
