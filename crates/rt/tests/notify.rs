//! sd_notify and the watchdog against a fake systemd: a unix datagram socket bound here,
//! handed over as the notify socket (directly, or as `$NOTIFY_SOCKET` to a child process).
//! No test asserts how soon anything happens: only what arrives, and in which order.

use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nerve_alloc_count::{CountingAllocator, allocations_in};
use nerve_rt::notify::{self, LoopProgress, Notifier, Watchdog, WatchdogTiming};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// The fake systemd end: a bound datagram socket and the messages it received.
struct FakeSystemd {
    socket: UnixDatagram,
    path: Option<PathBuf>,
}

impl FakeSystemd {
    fn at_path(test: &str) -> Self {
        let path = std::env::temp_dir().join(format!("nerve-notify-{}-{test}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let socket = UnixDatagram::bind(&path).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        Self {
            socket,
            path: Some(path),
        }
    }

    fn abstract_name(test: &str) -> (Self, String) {
        let name = format!("nerve-notify-{}-{test}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let socket = UnixDatagram::bind_addr(&addr).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        (Self { socket, path: None }, format!("@{name}"))
    }

    fn address(&self) -> String {
        self.path.as_ref().unwrap().display().to_string()
    }

    /// The next message, waiting up to `patience` (generous: a stalled VM is not a failure).
    fn next(&self, patience: Duration) -> Option<String> {
        let until = Instant::now() + patience;
        let mut buf = [0u8; 4096];
        while Instant::now() < until {
            if let Ok(n) = self.socket.recv(&mut buf) {
                return Some(String::from_utf8_lossy(&buf[..n]).into_owned());
            }
        }
        None
    }

    /// Every message until `last` arrives (included).
    fn until(&self, last: &str) -> Vec<String> {
        let mut got = Vec::new();
        while let Some(message) = self.next(Duration::from_secs(20)) {
            let done = message == last;
            got.push(message);
            if done {
                return got;
            }
        }
        panic!("{last} never arrived; got {got:?}");
    }
}

impl Drop for FakeSystemd {
    fn drop(&mut self) {
        if let Some(path) = &self.path {
            let _ = std::fs::remove_file(path);
        }
    }
}

fn kind(message: &str) -> &str {
    message.split('=').next().unwrap_or("")
}

/// A loop thread bumping the counter every millisecond until `stop`; returns its last count.
fn spawn_loop(progress: Arc<LoopProgress>, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut k = 0;
        while !stop.load(Ordering::Relaxed) {
            k += 1;
            progress.publish(k, k / 100, 1e-3);
            std::thread::sleep(Duration::from_millis(1));
        }
        k
    })
}

fn every(ms: u64) -> WatchdogTiming {
    WatchdogTiming {
        ping_every: Some(Duration::from_millis(ms)),
        status_every: Some(Duration::from_millis(ms)),
    }
}

#[test]
fn ready_status_watchdog_and_stopping_arrive_in_order() {
    let systemd = FakeSystemd::at_path("order");
    let notifier = Notifier::connect(&systemd.address()).unwrap();
    notifier.ready().unwrap();
    let progress = Arc::new(LoopProgress::new());
    let watchdog = Watchdog::spawn(
        Notifier::connect(&systemd.address()).unwrap(),
        progress.clone(),
        every(20),
        |p| {
            format!(
                "{} cycles, {} misses, |e| {:.1e}",
                p.cycles, p.misses, p.tracking_error
            )
        },
    )
    .unwrap();
    assert!(watchdog.is_running());
    let stop = Arc::new(AtomicBool::new(false));
    let looping = spawn_loop(progress, stop.clone());
    // Run until a few pings and status lines have come.
    let mut seen = vec![systemd.next(Duration::from_secs(20)).unwrap()];
    while seen.iter().filter(|m| kind(m) == "WATCHDOG").count() < 3 {
        seen.push(
            systemd
                .next(Duration::from_secs(20))
                .expect("pings keep coming"),
        );
    }
    stop.store(true, Ordering::Relaxed);
    looping.join().unwrap();
    watchdog.stop();
    notifier.stopping().unwrap();
    seen.extend(systemd.until("STOPPING=1"));

    assert_eq!(seen[0], "READY=1");
    assert_eq!(seen.last().unwrap(), "STOPPING=1");
    let middle = &seen[1..seen.len() - 1];
    assert!(
        middle
            .iter()
            .all(|m| m == "WATCHDOG=1" || m.starts_with("STATUS=")),
        "{seen:?}"
    );
    let status = middle
        .iter()
        .find(|m| m.starts_with("STATUS="))
        .expect("a status line");
    assert!(
        status.contains(" cycles, ") && status.contains("|e| 1.0e-3"),
        "{status}"
    );
}

#[test]
fn pings_stop_within_one_interval_of_a_stalled_loop() {
    let systemd = FakeSystemd::at_path("stall");
    let progress = Arc::new(LoopProgress::new());
    // Pings and status lines share one timer: each look sends its ping (if any) and then a
    // status line with the cycles it saw, so the status lines show what each look saw.
    let watchdog = Watchdog::spawn(
        Notifier::connect(&systemd.address()).unwrap(),
        progress.clone(),
        every(30),
        |p| format!("cycles {}", p.cycles),
    )
    .unwrap();
    let stall = Arc::new(AtomicBool::new(false));
    let looping = spawn_loop(progress, stall.clone());
    let mut before = Vec::new();
    while before
        .iter()
        .filter(|m: &&String| kind(m) == "STATUS")
        .count()
        < 4
    {
        before.push(systemd.next(Duration::from_secs(20)).unwrap());
    }
    // The loop hangs (it stops bumping the counter; its thread is gone).
    stall.store(true, Ordering::Relaxed);
    let last = looping.join().unwrap();
    let final_status = format!("STATUS=cycles {last}");
    let mut after = Vec::new();
    // Ten looks after the stall.
    while after
        .iter()
        .filter(|m: &&String| kind(m) == "STATUS")
        .count()
        < 10
    {
        after.push(
            systemd
                .next(Duration::from_secs(20))
                .expect("status lines go on"),
        );
    }
    watchdog.stop();

    assert!(
        before.iter().any(|m| m == "WATCHDOG=1"),
        "no ping while running: {before:?}"
    );
    // The first look that saw the final count may still ping (the counter moved since the
    // look before); no look after it may.
    let first_final = after
        .iter()
        .position(|m| *m == final_status)
        .unwrap_or_else(|| panic!("no look saw {last} cycles: {after:?}"));
    let late_pings: Vec<&String> = after[first_final + 1..]
        .iter()
        .filter(|m| kind(m) == "WATCHDOG")
        .collect();
    assert!(late_pings.is_empty(), "pings after the stall: {after:?}");
    assert!(after[first_final + 1..].contains(&final_status));
}

#[test]
fn the_loop_side_does_not_allocate() {
    let systemd = FakeSystemd::at_path("alloc");
    let progress = Arc::new(LoopProgress::new());
    let watchdog = Watchdog::spawn(
        Notifier::connect(&systemd.address()).unwrap(),
        progress.clone(),
        every(5),
        |p| format!("cycles {}", p.cycles),
    )
    .unwrap();
    // The watchdog thread formats and sends meanwhile; this thread's count must stay 0.
    let ((), allocations) = allocations_in(|| {
        for k in 0..200_000u64 {
            progress.publish(k, k / 7, k as f64 * 1e-9);
            progress.set_cycles(k + 1);
        }
    });
    assert_eq!(allocations, 0);
    assert!(
        systemd.next(Duration::from_secs(20)).is_some(),
        "the watchdog was running"
    );
    watchdog.stop();
}

#[test]
fn abstract_socket_names_work() {
    let (systemd, address) = FakeSystemd::abstract_name("abstract");
    let notifier = Notifier::connect(&address).unwrap();
    notifier.ready().unwrap();
    notifier.status("two\nlines").unwrap();
    assert_eq!(systemd.next(Duration::from_secs(20)).unwrap(), "READY=1");
    assert_eq!(
        systemd.next(Duration::from_secs(20)).unwrap(),
        "STATUS=two lines"
    );
}

// ---- through the environment, in a child process as systemd would start it ------------

const CHILD_ENV: &str = "NERVE_NOTIFY_CHILD";

/// The child: what a nerve process does under systemd, using only the environment.
fn child_body() {
    let progress = Arc::new(LoopProgress::new());
    let watchdog =
        Watchdog::from_env(progress.clone(), |p| format!("cycles {}", p.cycles)).unwrap();
    println!("watchdog thread running: {}", watchdog.is_running());
    notify::ready().unwrap();
    for k in 1..=300 {
        progress.set_cycles(k);
        std::thread::sleep(Duration::from_millis(1));
    }
    watchdog.stop();
    notify::stopping().unwrap();
}

/// Runs `test` in a child process with `env`, reading the fake socket while it runs (a
/// datagram receiver that does not read would fill up), until STOPPING=1 or the child's
/// end. Returns the messages and the child's stdout.
fn run_child(test: &str, env: &[(&str, &str)], systemd: &FakeSystemd) -> (Vec<String>, String) {
    let mut command = Command::new(std::env::current_exe().unwrap());
    command
        .args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, "1")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .env_remove("WATCHDOG_PID")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    for (k, v) in env {
        command.env(k, v);
    }
    let mut child = command.spawn().unwrap();
    let mut got = Vec::new();
    while child.try_wait().unwrap().is_none() {
        if let Some(message) = systemd.next(Duration::from_millis(50)) {
            got.push(message);
        }
    }
    while let Some(message) = systemd.next(Duration::from_millis(50)) {
        got.push(message);
    }
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success() && stdout.contains("1 passed"),
        "child failed:\n{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (got, stdout)
}

#[test]
fn a_service_with_watchdog_usec_pings_and_reports() {
    if std::env::var_os(CHILD_ENV).is_some() {
        return child_body();
    }
    let (systemd, address) = FakeSystemd::abstract_name("env");
    let (got, stdout) = run_child(
        "a_service_with_watchdog_usec_pings_and_reports",
        &[("NOTIFY_SOCKET", &address), ("WATCHDOG_USEC", "40000")],
        &systemd,
    );
    assert!(stdout.contains("watchdog thread running: true"), "{stdout}");
    assert_eq!(got.first().map(String::as_str), Some("READY=1"), "{got:?}");
    assert_eq!(
        got.last().map(String::as_str),
        Some("STOPPING=1"),
        "{got:?}"
    );
    assert!(got.iter().any(|m| m == "WATCHDOG=1"), "{got:?}");
}

#[test]
fn a_watchdog_for_another_pid_is_not_ours() {
    if std::env::var_os(CHILD_ENV).is_some() {
        return child_body();
    }
    let (systemd, address) = FakeSystemd::abstract_name("pid");
    let (got, _) = run_child(
        "a_watchdog_for_another_pid_is_not_ours",
        &[
            ("NOTIFY_SOCKET", &address),
            ("WATCHDOG_USEC", "40000"),
            ("WATCHDOG_PID", "1"),
        ],
        &systemd,
    );
    assert_eq!(
        got.last().map(String::as_str),
        Some("STOPPING=1"),
        "{got:?}"
    );
    assert!(!got.iter().any(|m| m == "WATCHDOG=1"), "{got:?}");
}

#[test]
fn outside_systemd_nothing_runs_and_nothing_fails() {
    if std::env::var_os(CHILD_ENV).is_some() {
        return child_body();
    }
    let (systemd, _) = FakeSystemd::abstract_name("outside");
    let (got, stdout) = run_child(
        "outside_systemd_nothing_runs_and_nothing_fails",
        &[],
        &systemd,
    );
    assert!(
        stdout.contains("watchdog thread running: false"),
        "{stdout}"
    );
    assert!(got.is_empty(), "{got:?}");
}

#[test]
fn a_malformed_notify_socket_is_an_error_naming_it() {
    let err = Notifier::connect("run/notify").unwrap_err();
    assert!(err.to_string().contains("\"run/notify\""), "{err}");
}
