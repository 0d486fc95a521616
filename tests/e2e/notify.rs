//! Every process as a systemd Type=notify service: a unix datagram socket of the test's
//! stands in for systemd's, one per process.

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::time::Duration;

use crate::harness::{Proc, SIGTERM, Scratch, TOLERANT, cell, namespace, realtime_lock};

/// A fake `$NOTIFY_SOCKET`.
fn socket(dir: &Path, role: &str) -> (UnixDatagram, String) {
    let path = dir.join(format!("{role}.notify"));
    let sock = UnixDatagram::bind(&path).unwrap();
    sock.set_nonblocking(true).unwrap();
    (sock, path.to_str().unwrap().to_owned())
}

/// Collects every datagram `sock` receives until the returned handle is stopped (a unix
/// datagram socket queues only ten, so it must be read while the process runs).
struct Listener {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<Vec<String>>,
}

impl Listener {
    fn new(sock: UnixDatagram) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let seen = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut all = Vec::new();
            while !seen.load(std::sync::atomic::Ordering::Relaxed) {
                all.extend(messages(&sock));
                std::thread::sleep(Duration::from_millis(5));
            }
            all.extend(messages(&sock));
            all
        });
        Self { stop, thread }
    }

    fn finish(self) -> Vec<String> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

/// Every datagram waiting now, one message each.
fn messages(sock: &UnixDatagram) -> Vec<String> {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = sock.recv(&mut buf) {
        out.push(String::from_utf8_lossy(&buf[..n]).into_owned());
    }
    out
}

/// The cycle count of a `STATUS=N cycles...` / `STATUS=N states...` message.
fn status_count(m: &str) -> Option<u64> {
    m.strip_prefix("STATUS=")?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn start(scratch: &Scratch, role: &str, cell: &Path, ns: &str, notify: &str) -> Proc {
    let out = scratch.path("run");
    Proc::start_with_env(
        &scratch.dir,
        &[
            role,
            cell.to_str().unwrap(),
            "--namespace",
            ns,
            "--out",
            out.to_str().unwrap(),
        ],
        // 200 ms: a ping every 100 ms.
        &[("NOTIFY_SOCKET", notify), ("WATCHDOG_USEC", "200000")],
    )
}

#[test]
fn every_process_says_ready_status_watchdog_and_stopping_in_order() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("notify");
    let ns = namespace("notify");
    let cell = cell(
        &scratch,
        "notify",
        "paper-two-link.toml",
        &format!("{TOLERANT}[loop]\nduration_s = 2.5\n"),
    );
    let roles = ["supervisor", "controller", "plant"];
    let mut listeners = Vec::new();
    let mut procs = Vec::new();
    for role in roles {
        let (sock, path) = socket(&scratch.dir, role);
        listeners.push(Listener::new(sock));
        procs.push(start(&scratch, role, &cell, &ns, &path));
    }
    for (role, p) in roles.iter().zip(procs) {
        let out = p.wait(Duration::from_secs(30));
        assert_eq!(
            out.status.code(),
            Some(0),
            "{role}: {}",
            crate::harness::text(&out.stderr)
        );
    }
    for (role, listener) in roles.iter().zip(listeners) {
        let m = listener.finish();
        assert_eq!(
            m.first().map(String::as_str),
            Some("READY=1"),
            "{role}: {m:?}"
        );
        assert_eq!(
            m.last().map(String::as_str),
            Some("STOPPING=1"),
            "{role}: {m:?}"
        );
        let pings = m.iter().filter(|x| *x == "WATCHDOG=1").count();
        assert!(
            pings >= 5,
            "{role}: {pings} pings in 2.5 s at 100 ms: {m:?}"
        );
        let statuses: Vec<u64> = m.iter().filter_map(|x| status_count(x)).collect();
        assert!(statuses.len() >= 2, "{role}: {m:?}");
        assert!(
            statuses.windows(2).all(|w| w[0] <= w[1]) && *statuses.last().unwrap() > 0,
            "{role}: the status counts cycles: {statuses:?}"
        );
    }
}

#[test]
fn a_stalled_loop_stops_the_watchdog_pings_within_one_interval() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("notify-stall");
    let ns = namespace("notify-stall");
    let cell = cell(
        &scratch,
        "stall",
        "paper-two-link.toml",
        &format!("{TOLERANT}[loop]\nduration_s = 20.0\n[faults]\nloop_stall_at_s = 1.0\n"),
    );
    let (sock, path) = socket(&scratch.dir, "plant");
    let listener = Listener::new(sock);
    let _supervisor = start(&scratch, "supervisor", &cell, &ns, "");
    let _controller = start(&scratch, "controller", &cell, &ns, "");
    let plant = start(&scratch, "plant", &cell, &ns, &path);
    // The stall comes at t = 1 s; the status lines of the next seconds show it.
    std::thread::sleep(Duration::from_secs(6));
    plant.signal(SIGTERM);
    plant.wait(Duration::from_secs(20));
    let m = listener.finish();
    assert_eq!(m.first().map(String::as_str), Some("READY=1"), "{m:?}");
    // The loop stopped at cycle 1000; the status line says so once a second. Pings stop
    // within one watchdog interval of the stall, so none follows the second status line
    // that shows that count (a second after the first) while it stands. (SIGTERM then ends
    // the stall, and the loop, running again, brings the arm to rest before it ends.)
    let finals: Vec<usize> = m
        .iter()
        .enumerate()
        .filter(|(_, x)| status_count(x) == Some(1000))
        .map(|(i, _)| i)
        .collect();
    assert!(finals.len() >= 3, "{m:?}");
    let pings_before = m[..finals[0]].iter().filter(|x| *x == "WATCHDOG=1").count();
    assert!(pings_before >= 5, "it pinged while the loop ran: {m:?}");
    assert!(
        !m[finals[1]..=finals[finals.len() - 1]]
            .iter()
            .any(|x| x == "WATCHDOG=1"),
        "a ping after the loop stalled: {m:?}"
    );
    assert_eq!(m.last().map(String::as_str), Some("STOPPING=1"), "{m:?}");
}
