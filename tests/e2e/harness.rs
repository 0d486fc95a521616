//! A scratch directory per test and a way to run `nerve` in it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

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
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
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
    let mut args = vec![
        role,
        cell.to_str().unwrap(),
        "--namespace",
        ns,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    Proc::start(&scratch.dir, &args)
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
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

unsafe extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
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
