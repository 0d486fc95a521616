//! Telling systemd the truth: readiness, status, stopping and a watchdog that only pings
//! while the control loop makes progress.
//!
//! # The protocol
//!
//! systemd passes a Type=notify service the address of a unix datagram socket in
//! `$NOTIFY_SOCKET`: a path (`/run/systemd/notify`) or, starting with `@`, an abstract name.
//! Each message is one datagram of newline-separated `KEY=value` lines (`READY=1`,
//! `STATUS=...`, `STOPPING=1`, `WATCHDOG=1`); systemd learns the sender from the socket's
//! credentials. That is the whole protocol (sd_notify(3)), so it is written here on std's
//! `UnixDatagram` rather than taken from the `sd-notify` crate: std names abstract sockets
//! itself, one socket is opened once and kept (the crate opens one per message), and the
//! environment is read once, without being modified. Outside systemd (`NOTIFY_SOCKET` unset)
//! every call is a no-op.
//!
//! # The watchdog
//!
//! With `WatchdogSec=`, systemd sets `WATCHDOG_USEC` (and `WATCHDOG_PID`) and kills the
//! service when no `WATCHDOG=1` arrives within that time. Pinging from the loop thread would
//! add a syscall to the cycle, and pinging from any other thread unconditionally would keep
//! a hung loop alive. So the loop thread only bumps a counter in a [`LoopProgress`] (atomic
//! stores, no syscall, no allocation), and a [`Watchdog`] thread under normal scheduling
//! looks at it every `WATCHDOG_USEC / 2`: it pings only when the counter has moved since its
//! last look. When the loop stops, the last ping is sent by the first look that still saw it
//! move, at most one interval after the stall; systemd's timeout then runs out.
//!
//! The same thread sends `STATUS=` lines (by default once a second) built from the values the
//! loop publishes in the same [`LoopProgress`]: cycles, misses and the tracking error (as
//! `f64` bits). Formatting and the `sendto` happen on the watchdog thread.
//!
//! ```no_run
//! use std::sync::Arc;
//! use nerve_rt::notify::{self, LoopProgress, Watchdog};
//!
//! let progress = Arc::new(LoopProgress::new());
//! let watchdog = Watchdog::from_env(progress.clone(), |p| {
//!     format!("{} cycles, {} misses, |e| {:.3e} m", p.cycles, p.misses, p.tracking_error)
//! })?;
//! notify::ready()?; // once the handshake with the peers is complete
//! for k in 1..=1000u64 {
//!     // ... one cycle ...
//!     progress.publish(k, 0, 1e-4); // three relaxed atomic stores
//! }
//! watchdog.stop(); // the loop has ended: no more pings
//! notify::stopping()?;
//! # Ok::<(), std::io::Error>(())
//! ```

use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::thread::spawn_normal_thread;

/// Stack of the watchdog thread: it formats one short line and sends one datagram.
pub const WATCHDOG_STACK_BYTES: usize = 128 * 1024;

/// How often the watchdog thread sends `STATUS=` by default.
pub const DEFAULT_STATUS_INTERVAL: Duration = Duration::from_secs(1);

/// A connection to systemd's notification socket, or nothing (every send is a no-op).
#[derive(Debug)]
pub struct Notifier {
    target: Option<(UnixDatagram, SocketAddr)>,
}

impl Notifier {
    /// A notifier that sends nothing (not running under systemd).
    pub fn disabled() -> Self {
        Self { target: None }
    }

    /// The notifier `$NOTIFY_SOCKET` names; disabled when it is unset or empty. An address
    /// that is neither a path nor `@abstract` is an error naming it.
    pub fn from_env() -> io::Result<Self> {
        match std::env::var_os("NOTIFY_SOCKET") {
            None => Ok(Self::disabled()),
            Some(value) if value.is_empty() => Ok(Self::disabled()),
            Some(value) => Self::connect(&value.to_string_lossy()),
        }
    }

    /// A notifier sending to `address`: an absolute path, or `@name` for an abstract socket
    /// (sd_notify(3)'s two forms).
    pub fn connect(address: &str) -> io::Result<Self> {
        let addr = parse_address(address)?;
        let socket = UnixDatagram::unbound()?;
        // Never block: a unix datagram receiver queues only net.unix.max_dgram_qlen
        // messages (10 by default; systemd raises it), and a watchdog thread stuck in
        // sendto could not be stopped. A full queue drops the message with an error.
        socket.set_nonblocking(true)?;
        Ok(Self {
            target: Some((socket, addr)),
        })
    }

    /// True when messages go somewhere.
    pub fn is_enabled(&self) -> bool {
        self.target.is_some()
    }

    /// `READY=1`: start-up is complete (for nerve: the handshake with the peers).
    pub fn ready(&self) -> io::Result<()> {
        self.send("READY=1")
    }

    /// `STATUS=text`: a one-line status `systemctl status` shows. Newlines become spaces
    /// (each line of a message is a separate assignment).
    pub fn status(&self, text: &str) -> io::Result<()> {
        if !self.is_enabled() {
            return Ok(());
        }
        self.send(&format!("STATUS={}", text.replace(['\n', '\r'], " ")))
    }

    /// `STOPPING=1`: an orderly end has begun (systemd stops the watchdog timer).
    pub fn stopping(&self) -> io::Result<()> {
        self.send("STOPPING=1")
    }

    /// `WATCHDOG=1`: one keep-alive ping.
    pub fn watchdog(&self) -> io::Result<()> {
        self.send("WATCHDOG=1")
    }

    /// Sends one raw message (newline-separated `KEY=value` lines). One non-blocking
    /// `sendto`; no-op when disabled.
    pub fn send(&self, message: &str) -> io::Result<()> {
        let Some((socket, addr)) = &self.target else {
            return Ok(());
        };
        let sent = socket
            .send_to_addr(message.as_bytes(), addr)
            .map_err(|e| match e.kind() {
                io::ErrorKind::WouldBlock => io::Error::new(
                    e.kind(),
                    format!("sd_notify: the notify socket's queue is full, {message:?} dropped"),
                ),
                _ => e,
            })?;
        if sent != message.len() {
            return Err(io::Error::other(format!(
                "sd_notify: sent {sent} of {} bytes",
                message.len()
            )));
        }
        Ok(())
    }
}

fn parse_address(address: &str) -> io::Result<SocketAddr> {
    if let Some(name) = address.strip_prefix('@') {
        SocketAddr::from_abstract_name(name.as_bytes())
    } else if address.starts_with('/') {
        SocketAddr::from_pathname(address)
    } else {
        Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "NOTIFY_SOCKET={address:?}: expected an absolute path or @abstract-name \
                 (sd_notify(3)); other forms (vsock:) are not supported"
            ),
        ))
    }
}

/// The process-wide notifier from `$NOTIFY_SOCKET`, read on first use.
fn global() -> io::Result<&'static Notifier> {
    static GLOBAL: OnceLock<Result<Notifier, String>> = OnceLock::new();
    GLOBAL
        .get_or_init(|| Notifier::from_env().map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e.clone()))
}

/// `READY=1` to `$NOTIFY_SOCKET` (no-op when unset).
pub fn ready() -> io::Result<()> {
    global()?.ready()
}

/// `STATUS=text` to `$NOTIFY_SOCKET` (no-op when unset).
pub fn status(text: &str) -> io::Result<()> {
    global()?.status(text)
}

/// `STOPPING=1` to `$NOTIFY_SOCKET` (no-op when unset).
pub fn stopping() -> io::Result<()> {
    global()?.stopping()
}

/// `WATCHDOG=1` to `$NOTIFY_SOCKET` (no-op when unset). A loop should not call this itself:
/// use a [`Watchdog`] thread.
pub fn watchdog() -> io::Result<()> {
    global()?.watchdog()
}

/// The watchdog timeout systemd asks this process to honour: `$WATCHDOG_USEC`, unless
/// `$WATCHDOG_PID` names another process. `None` without a watchdog.
pub fn watchdog_timeout_from_env() -> io::Result<Option<Duration>> {
    let usec = std::env::var("WATCHDOG_USEC").ok();
    let pid = std::env::var("WATCHDOG_PID").ok();
    watchdog_timeout(usec.as_deref(), pid.as_deref(), std::process::id())
}

/// [`watchdog_timeout_from_env`] on given values (sd_watchdog_enabled(3)'s rules): unset or
/// `0` means no watchdog; a `WATCHDOG_PID` other than `my_pid` means the watchdog is for
/// another process; anything unparsable is an error naming the variable.
pub fn watchdog_timeout(
    usec: Option<&str>,
    pid: Option<&str>,
    my_pid: u32,
) -> io::Result<Option<Duration>> {
    let invalid = |what: &str, value: &str| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{what}={value:?} is not a positive integer"),
        )
    };
    let Some(usec) = usec else { return Ok(None) };
    let micros: u64 = usec
        .trim()
        .parse()
        .map_err(|_| invalid("WATCHDOG_USEC", usec))?;
    if let Some(pid) = pid {
        let owner: u32 = pid
            .trim()
            .parse()
            .map_err(|_| invalid("WATCHDOG_PID", pid))?;
        if owner != my_pid {
            return Ok(None);
        }
    }
    Ok((micros > 0).then(|| Duration::from_micros(micros)))
}

/// What a control loop publishes for the watchdog thread: a progress counter (cycles) and the
/// figures for the status line. Written by the loop thread with relaxed atomic stores only:
/// no lock, no syscall, no allocation.
#[derive(Debug)]
pub struct LoopProgress {
    cycles: AtomicU64,
    misses: AtomicU64,
    tracking_error_bits: AtomicU64,
}

/// One reading of a [`LoopProgress`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Cycles completed: the watchdog pings only while this moves.
    pub cycles: u64,
    /// Deadline misses so far.
    pub misses: u64,
    /// The latest tracking error (m or rad); NaN until one is published.
    pub tracking_error: f64,
}

impl LoopProgress {
    /// Zero cycles and misses, tracking error NaN (not known yet).
    pub const fn new() -> Self {
        Self {
            cycles: AtomicU64::new(0),
            misses: AtomicU64::new(0),
            tracking_error_bits: AtomicU64::new(f64::NAN.to_bits()),
        }
    }

    /// Publishes the loop's figures after a cycle: three relaxed stores.
    #[inline]
    pub fn publish(&self, cycles: u64, misses: u64, tracking_error: f64) {
        self.cycles.store(cycles, Ordering::Relaxed);
        self.misses.store(misses, Ordering::Relaxed);
        self.tracking_error_bits
            .store(tracking_error.to_bits(), Ordering::Relaxed);
    }

    /// Publishes only the progress counter (a loop without misses or an error to report).
    #[inline]
    pub fn set_cycles(&self, cycles: u64) {
        self.cycles.store(cycles, Ordering::Relaxed);
    }

    /// The current figures (each value is whole; together they may straddle a cycle).
    pub fn read(&self) -> Progress {
        Progress {
            cycles: self.cycles.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            tracking_error: f64::from_bits(self.tracking_error_bits.load(Ordering::Relaxed)),
        }
    }
}

impl Default for LoopProgress {
    fn default() -> Self {
        Self::new()
    }
}

/// How often the watchdog thread pings and reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogTiming {
    /// Look at the progress counter (and ping if it moved) this often; `None`: never ping.
    pub ping_every: Option<Duration>,
    /// Send `STATUS=` this often; `None`: never.
    pub status_every: Option<Duration>,
}

impl WatchdogTiming {
    /// Pings at half the watchdog timeout (sd_watchdog_enabled(3)'s advice), status lines
    /// every [`DEFAULT_STATUS_INTERVAL`].
    pub fn for_timeout(timeout: Option<Duration>) -> Self {
        Self {
            ping_every: timeout.map(|t| t / 2),
            status_every: Some(DEFAULT_STATUS_INTERVAL),
        }
    }
}

/// The watchdog thread. Stop it with [`Watchdog::stop`] when the loop has ended (dropping it
/// stops it too); from then on nothing is sent.
#[derive(Debug)]
pub struct Watchdog {
    stop: Arc<(Mutex<bool>, Condvar)>,
    thread: Option<JoinHandle<()>>,
}

impl Watchdog {
    /// The watchdog systemd asked for: pings every `WATCHDOG_USEC / 2` while `progress`
    /// moves and a status line (from `format_status`) once a second, sent to
    /// `$NOTIFY_SOCKET`. Outside systemd it starts no thread and does nothing.
    pub fn from_env<F>(progress: Arc<LoopProgress>, format_status: F) -> io::Result<Self>
    where
        F: FnMut(&Progress) -> String + Send + 'static,
    {
        let notifier = Notifier::from_env()?;
        if !notifier.is_enabled() {
            return Ok(Self::idle());
        }
        let timing = WatchdogTiming::for_timeout(watchdog_timeout_from_env()?);
        Self::spawn(notifier, progress, timing, format_status)
    }

    /// A watchdog sending to `notifier` with the given timing. The thread runs under normal
    /// scheduling (SCHED_OTHER, whatever the spawning thread has) on a small stack.
    pub fn spawn<F>(
        notifier: Notifier,
        progress: Arc<LoopProgress>,
        timing: WatchdogTiming,
        format_status: F,
    ) -> io::Result<Self>
    where
        F: FnMut(&Progress) -> String + Send + 'static,
    {
        if !notifier.is_enabled() || (timing.ping_every.is_none() && timing.status_every.is_none())
        {
            return Ok(Self::idle());
        }
        for every in [timing.ping_every, timing.status_every]
            .into_iter()
            .flatten()
        {
            if every.is_zero() {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    "watchdog intervals must be longer than zero",
                ));
            }
        }
        let stop = Arc::new((Mutex::new(false), Condvar::new()));
        let stop_seen = stop.clone();
        // Normal scheduling: the loop it watches may be SCHED_FIFO, and it must never
        // compete with it.
        let thread = spawn_normal_thread("watchdog", WATCHDOG_STACK_BYTES, move || {
            watch(&notifier, &progress, timing, format_status, &stop_seen);
        })?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }

    fn idle() -> Self {
        Self {
            stop: Arc::new((Mutex::new(false), Condvar::new())),
            thread: None,
        }
    }

    /// True when a thread is running (under systemd with a notify socket).
    pub fn is_running(&self) -> bool {
        self.thread.is_some()
    }

    /// Stops the thread and waits for it: after this returns nothing more is sent.
    pub fn stop(mut self) {
        self.shut_down();
    }

    fn shut_down(&mut self) {
        let (flag, wake) = &*self.stop;
        *flag.lock().unwrap_or_else(|p| p.into_inner()) = true;
        wake.notify_all();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// The watchdog thread's loop: sleep until the next ping or status is due (or the stop
/// flag), take one reading, ping if the counter moved since the last look, report.
fn watch<F>(
    notifier: &Notifier,
    progress: &LoopProgress,
    timing: WatchdogTiming,
    mut format_status: F,
    stop: &(Mutex<bool>, Condvar),
) where
    F: FnMut(&Progress) -> String,
{
    let start = Instant::now();
    let mut next_ping = timing.ping_every.map(|every| start + every);
    let mut next_status = timing.status_every.map(|every| start + every);
    let mut last_cycles = progress.read().cycles;
    let (flag, wake) = stop;
    let mut stopped = flag.lock().unwrap_or_else(|p| p.into_inner());
    loop {
        let due = [next_ping, next_status].into_iter().flatten().min();
        let Some(due) = due else { return };
        while !*stopped {
            let now = Instant::now();
            if now >= due {
                break;
            }
            stopped = wake
                .wait_timeout(stopped, due - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        if *stopped {
            return;
        }
        let now = Instant::now();
        let reading = progress.read();
        if let (Some(at), Some(every)) = (next_ping, timing.ping_every)
            && now >= at
        {
            if reading.cycles != last_cycles {
                last_cycles = reading.cycles;
                // A failed send cannot be reported anywhere useful; systemd's timeout is
                // the consequence.
                let _ = notifier.watchdog();
            }
            next_ping = Some(next_after(at, every, now));
        }
        if let (Some(at), Some(every)) = (next_status, timing.status_every)
            && now >= at
        {
            let _ = notifier.status(&format_status(&reading));
            next_status = Some(next_after(at, every, now));
        }
    }
}

/// The next multiple of `every` after `at` that is later than `now` (a late thread does not
/// burst through the missed ones).
fn next_after(at: Instant, every: Duration, now: Instant) -> Instant {
    let mut next = at + every;
    if next <= now {
        next = now + every;
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_timeout_follows_sd_watchdog_enabled() {
        let t = |u, p| watchdog_timeout(u, p, 42).unwrap();
        assert_eq!(t(None, None), None);
        assert_eq!(t(Some("0"), None), None);
        assert_eq!(t(Some("2000000"), None), Some(Duration::from_secs(2)));
        assert_eq!(t(Some("2000000"), Some("42")), Some(Duration::from_secs(2)));
        assert_eq!(t(Some("2000000"), Some("7")), None);
        let err = watchdog_timeout(Some("2s"), None, 42).unwrap_err();
        assert!(err.to_string().contains("WATCHDOG_USEC"), "{err}");
        let err = watchdog_timeout(Some("1"), Some("x"), 42).unwrap_err();
        assert!(err.to_string().contains("WATCHDOG_PID"), "{err}");
    }

    #[test]
    fn addresses_are_paths_or_abstract_names() {
        assert!(parse_address("/run/systemd/notify").is_ok());
        let abstract_addr = parse_address("@nerve/notify").unwrap();
        assert_eq!(abstract_addr.as_abstract_name(), Some(&b"nerve/notify"[..]));
        let err = parse_address("vsock:2:1234").unwrap_err();
        assert!(err.to_string().contains("vsock:2:1234"), "{err}");
    }

    #[test]
    fn a_disabled_notifier_sends_nothing_and_succeeds() {
        let n = Notifier::disabled();
        assert!(!n.is_enabled());
        n.ready().unwrap();
        n.status("x").unwrap();
        n.watchdog().unwrap();
        n.stopping().unwrap();
    }

    #[test]
    fn progress_reads_what_was_published() {
        let p = LoopProgress::new();
        assert!(p.read().tracking_error.is_nan());
        p.publish(7, 2, 1.5e-3);
        assert_eq!(
            p.read(),
            Progress {
                cycles: 7,
                misses: 2,
                tracking_error: 1.5e-3
            }
        );
        p.set_cycles(8);
        assert_eq!(p.read().cycles, 8);
    }

    #[test]
    fn a_late_thread_skips_missed_slots() {
        let t0 = Instant::now();
        let every = Duration::from_millis(10);
        assert_eq!(next_after(t0, every, t0), t0 + every);
        let late = t0 + Duration::from_millis(35);
        assert_eq!(next_after(t0, every, late), late + every);
    }
}
