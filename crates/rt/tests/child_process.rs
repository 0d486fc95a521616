//! Process-wide set-up (mlockall) in child processes, so the test harness's
//! own memory is never locked. Each test re-runs this binary, filtered to
//! itself, with `NERVE_RT_CHILD` set; the child branch does the real work.

use std::process::Command;

use nerve_rt::{DEFAULT_STACK_BYTES, Outcome, RtRequest, apply, spawn_normal_thread};
use nix::unistd::Uid;

const CHILD_ENV: &str = "NERVE_RT_CHILD";

/// In the parent: runs `test` in a child process and checks it passed.
/// Returns true in the child, which then runs the test body.
fn in_child(test: &str) -> bool {
    if std::env::var_os(CHILD_ENV).is_some() {
        return true;
    }
    let out = Command::new(std::env::current_exe().unwrap())
        .args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, "1")
        .output()
        .expect("spawn child test process");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!(
        "--- child {test} ---\n{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "child {test} failed");
    assert!(stdout.contains("1 passed"), "child ran no test");
    false
}

fn last_allowed_cpu() -> usize {
    let allowed = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)).unwrap();
    (0..nix::sched::CpuSet::count())
        .rev()
        .find(|&c| allowed.is_set(c).unwrap_or(false))
        .unwrap()
}

fn locked_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmLck:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn full_request() {
    if !in_child("full_request") {
        return;
    }
    let (report, guard) = apply(&RtRequest {
        priority: Some(80),
        cpu: Some(last_allowed_cpu()),
        lock_memory: true,
        dma_latency: true,
    });
    println!("apply() as uid {}:\n{report}", Uid::effective());
    println!("VmLck after apply: {} kB", locked_kib());

    // A small-stack thread can still be spawned under MCL_FUTURE.
    let worker = spawn_normal_thread("rt-child", DEFAULT_STACK_BYTES, || 42).unwrap();
    assert_eq!(worker.join().unwrap(), 42);

    if !nerve_testkit::precondition(Uid::effective().is_root(), "root, for the full request") {
        return;
    }
    assert!(matches!(report.scheduling, Outcome::Applied(_)), "{report}");
    assert!(matches!(report.affinity, Outcome::Applied(_)), "{report}");
    assert!(
        matches!(report.memory_lock, Outcome::Applied(_)),
        "{report}"
    );
    assert!(locked_kib() > 0, "mlockall applied but nothing is locked");
    if std::path::Path::new("/dev/cpu_dma_latency").exists() {
        assert!(guard.holds_dma_latency(), "{report}");
    }
}

/// As root, drop to an unprivileged user with the stock limits and check
/// every refusal says what to change.
#[test]
fn unprivileged_failures_are_actionable() {
    if !nerve_testkit::precondition(Uid::effective().is_root(), "root, to drop privileges") {
        return;
    }
    if !in_child("unprivileged_failures_are_actionable") {
        return;
    }
    set_limit(libc::RLIMIT_MEMLOCK, 64 * 1024);
    set_limit(libc::RLIMIT_RTPRIO, 0);
    nix::unistd::setuid(Uid::from_raw(65534)).expect("setuid(nobody)");

    let (report, _guard) = apply(&RtRequest {
        priority: Some(80),
        cpu: Some(last_allowed_cpu()),
        lock_memory: true,
        dma_latency: true,
    });
    println!("apply() as uid {}:\n{report}", Uid::effective());

    let reason = |o: &Outcome| match o {
        Outcome::Failed(why) => why.clone(),
        other => panic!("expected Failed, got {other:?}\n{report}"),
    };
    let scheduling = reason(&report.scheduling);
    assert!(
        scheduling.contains("Operation not permitted"),
        "{scheduling}"
    );
    assert!(scheduling.contains("RLIMIT_RTPRIO is 0"), "{scheduling}");
    let memory = reason(&report.memory_lock);
    assert!(memory.contains("RLIMIT_MEMLOCK is 64 KiB"), "{memory}");
    assert!(reason(&report.dma_latency).contains("/dev/cpu_dma_latency"));
    // Pinning your own thread needs no privilege.
    assert!(matches!(report.affinity, Outcome::Applied(_)), "{report}");
}

fn set_limit(resource: libc::__rlimit_resource_t, value: u64) {
    let lim = libc::rlimit {
        rlim_cur: value,
        rlim_max: value,
    };
    // SAFETY: `lim` is a valid rlimit.
    assert_eq!(unsafe { libc::setrlimit(resource, &lim) }, 0);
}
