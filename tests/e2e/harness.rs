//! A scratch directory per test and a way to run `nerve` in it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// Generous deadline handling, so a loaded CI machine (or this VM's 10-130 ms stalls) does
/// not safe-stop a run that tests something else.
pub const TOLERANT: &str = "[plant]\nmax_missed_cycles = 200\n[supervisor]\nheartbeat_timeout_ms = 1000.0\nplant_timeout_ms = 2000.0\n";

/// A directory removed when the test ends (pass or fail).
pub struct Scratch {
    pub dir: PathBuf,
}

impl Scratch {
    pub fn new(test: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("nerve-e2e-{}-{}-{n}", std::process::id(), test));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self { dir }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for Scratch {
    /// Removed, unless NERVE_E2E_KEEP is set (to look at a failed test's run directories).
    fn drop(&mut self) {
        if std::env::var_os("NERVE_E2E_KEEP").is_none() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The repository's configs/ directory.
pub fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name)
}

/// Runs `nerve ARGS` in `cwd` and returns its output.
pub fn nerve(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nerve"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("nerve runs")
}

/// `ROLE CELL --namespace NS --out OUT EXTRA...`: how every test starts a cell's process.
fn role_args<'a>(
    role: &'a str,
    cell: &'a Path,
    ns: &'a str,
    out: &'a Path,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        role,
        cell.to_str().unwrap(),
        "--namespace",
        ns,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    args
}

/// `nerve run CELL --namespace NS --out OUT EXTRA...`, to its end.
pub fn nerve_run(scratch: &Scratch, cell: &Path, ns: &str, out: &Path, extra: &[&str]) -> Output {
    nerve(&scratch.dir, &role_args("run", cell, ns, out, extra))
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Real-time runs take the machine's two cores; run them one at a time so one test's
/// processes do not make another's miss deadlines.
pub fn realtime_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A namespace no other test (or test run) uses.
pub fn namespace(test: &str) -> String {
    format!("e2e-{}-{test}", std::process::id())
}

/// Writes `name.toml` into the scratch directory: `base` from configs/ extended by `extra`.
pub fn cell(scratch: &Scratch, name: &str, base: &str, extra: &str) -> PathBuf {
    let path = scratch.path(&format!("{name}.toml"));
    std::fs::write(
        &path,
        format!("extends = \"{}\"\n{extra}", config(base).display()),
    )
    .unwrap();
    path
}

/// Starts `nerve ROLE CELL --namespace NS --out OUT EXTRA...` in the scratch directory.
pub fn start(
    scratch: &Scratch,
    role: &str,
    cell: &Path,
    ns: &str,
    out: &Path,
    extra: &[&str],
) -> Proc {
    Proc::start(&scratch.dir, &role_args(role, cell, ns, out, extra))
}

/// A child process killed (SIGKILL) if the test lets go of it still running.
pub struct Proc {
    pub child: std::process::Child,
}

impl Proc {
    pub fn start(cwd: &Path, args: &[&str]) -> Self {
        Self::start_with_env(cwd, args, &[])
    }

    /// As [`Proc::start`], with extra environment variables.
    pub fn start_with_env(cwd: &Path, args: &[&str], env: &[(&str, &str)]) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_nerve"))
            .args(args)
            .envs(env.iter().copied())
            .current_dir(cwd)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("nerve starts");
        Self { child }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc_kill(self.pid(), signal) };
    }

    /// Waits for the exit (bounded, so a hung child fails the test instead of hanging it).
    pub fn wait(mut self, patience: std::time::Duration) -> Output {
        let until = std::time::Instant::now() + patience;
        loop {
            if self.child.try_wait().unwrap().is_some() {
                break;
            }
            if std::time::Instant::now() > until {
                let _ = self.child.kill();
                let out = self.take_output();
                panic!(
                    "nerve did not exit within {patience:?}; stderr:\n{}",
                    text(&out.stderr)
                );
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        self.take_output()
    }

    fn take_output(&mut self) -> Output {
        let child = std::mem::replace(&mut self.child, Command::new("true").spawn().unwrap());
        child.wait_with_output().unwrap()
    }
}

impl Drop for Proc {
    /// Kills a `nerve` the test let go of, and its children: `nerve run` starts each of its
    /// processes in a process group of its own, so they would outlive it.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let pid = self.pid();
            let children = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
                .unwrap_or_default();
            // The children first, while their parent is alive to keep their pids theirs
            // (reaped by nobody else).
            for child in children.split_whitespace().filter_map(|p| p.parse().ok()) {
                // SAFETY: kill(2) on a child of our own child.
                unsafe { libc_kill(child, SIGKILL) };
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

unsafe extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}

/// The pid of `nerve <role>`, a child of `parent` (a `nerve run`).
pub fn child_pid(parent: i32, role: &str) -> Option<i32> {
    let children = std::fs::read_to_string(format!("/proc/{parent}/task/{parent}/children"))
        .unwrap_or_default();
    children.split_whitespace().find_map(|pid| {
        let cmdline = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        (cmdline.split('\0').nth(1) == Some(role)).then(|| pid.parse().ok())?
    })
}

/// Sends `signal` to process `pid`.
pub fn signal(pid: i32, signal: i32) {
    // SAFETY: kill(2) on a process the test started (or its child).
    unsafe { libc_kill(pid, signal) };
}

/// Sends `signal` to `nerve <role>`, a child of `parent` (a `nerve run`).
pub fn kill_child(parent: i32, role: &str, signal: i32) {
    let children = std::fs::read_to_string(format!("/proc/{parent}/task/{parent}/children"))
        .unwrap_or_default();
    for pid in children.split_whitespace() {
        let cmdline = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if cmdline.split('\0').nth(1) == Some(role) {
            // SAFETY: kill(2) on a child of our own child.
            unsafe { libc_kill(pid.parse().unwrap(), signal) };
            return;
        }
    }
    panic!("no {role} child of {parent}: {children:?}");
}

pub const SIGKILL: i32 = 9;
pub const SIGTERM: i32 = 15;
pub const SIGCONT: i32 = 18;
pub const SIGSTOP: i32 = 19;

pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// Waits until `path` exists (the supervisor creates its files at start).
pub fn wait_for_file(path: &Path, patience: std::time::Duration) {
    let until = std::time::Instant::now() + patience;
    while !path.exists() {
        assert!(
            std::time::Instant::now() < until,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Every cell process made no allocation in its loop.
pub fn assert_no_loop_allocations(out: &Path) {
    for s in [
        "plant-status.json",
        "controller-status.json",
        "supervisor-status.json",
    ] {
        assert_eq!(json(&out.join(s))["cycle_allocations"], 0, "{s}");
    }
}

/// Every sample of type `T` in a run's recording, ordered by `seq`.
pub fn recorded<T: nerve_ipc::Fields>(out: &Path, seq: impl Fn(&T) -> u64) -> Vec<T> {
    let mut all: Vec<T> = nerve_report::recording::read_messages(&out.join("recording.mcap"))
        .unwrap()
        .into_iter()
        .filter(|m| m.topic == T::TOPIC)
        .map(|m| nerve_ipc::cdr::decode::<T>(&m.data).unwrap())
        .collect();
    all.sort_by_key(seq);
    all
}

/// The supervisor's references, tick by tick, from a run's recording.
pub fn references(out: &Path) -> Vec<nerve_ipc::ReferenceSample> {
    recorded(out, |r: &nerve_ipc::ReferenceSample| r.seq)
}

/// The references within the `[motion]` limits of the cell in `cell_file`: velocity and
/// acceleration at every tick, jerk over every pair of consecutive ticks.
pub fn assert_within_limits(cell_file: &Path, refs: &[nerve_ipc::ReferenceSample]) {
    let cell = nerve_config::CellConfig::load(cell_file).unwrap_or_else(|e| panic!("{e}"));
    let limits = nerve_motion::Limits::from_cell(&cell);
    let tick = 1.0 / cell.timing.rate_hz;
    let (mut v_worst, mut a_worst, mut j_worst) = ([0.0f64; 8], [0.0f64; 8], [0.0f64; 8]);
    for w in refs.windows(2) {
        for i in 0..limits.dim {
            v_worst[i] = v_worst[i].max(w[1].v[i].abs());
            a_worst[i] = a_worst[i].max(w[1].a[i].abs());
            if w[1].seq == w[0].seq + 1 {
                j_worst[i] = j_worst[i].max(((w[1].a[i] - w[0].a[i]) / tick).abs());
            }
        }
    }
    for i in 0..limits.dim {
        assert!(
            v_worst[i] <= limits.velocity[i] * (1.0 + 1e-9)
                && a_worst[i] <= limits.acceleration[i] * (1.0 + 1e-9)
                && j_worst[i] <= limits.jerk[i] * (1.0 + 1e-6),
            "axis {i}: velocity {}, acceleration {}, jerk {} against {limits:?}",
            v_worst[i],
            a_worst[i],
            j_worst[i]
        );
    }
}
