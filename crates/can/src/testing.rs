//! Support for interop tests that run a Python reference peer (python-can, canopen) on a
//! udp_multicast bus: a unique port per test, a check that the modules are installed, and a
//! child process that is killed when the test ends.
//!
//! A missing module fails the test with the reason, unless `NERVE_ALLOW_SKIP=1` is set,
//! in which case [`require_python_modules`] returns false and the test returns early.

use std::io::{BufRead, BufReader, Read};
use std::net::{Ipv6Addr, SocketAddr, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::{CanBus, Received};

/// The next frame on `bus` within `timeout`, waiting on it in between; `None` when none
/// came. Allocation-free.
pub fn receive_within(bus: &mut impl CanBus, timeout: Duration) -> Option<Received> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(r) = bus.try_receive().expect("read the bus") {
            return Some(r);
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return None;
        }
        bus.wait_readable(left).expect("wait for the bus");
    }
}

/// The interpreter the peers run under.
pub const PYTHON: &str = "python3";

/// A UDP port no other socket on this host holds now: the kernel's pick for an ephemeral
/// bind. Tests that each take one never share a bus, whatever runs in parallel.
pub fn unique_port() -> u16 {
    UdpSocket::bind(SocketAddr::new(Ipv6Addr::UNSPECIFIED.into(), 0))
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("bind an ephemeral UDP port")
}

/// Checks that `python3` imports each `(module, version)` at exactly that version.
/// Panics with the reason when one is missing, unless `NERVE_ALLOW_SKIP=1`: then it prints
/// the reason and returns false.
pub fn require_python_modules(modules: &[(&str, &str)]) -> bool {
    let mut script = String::from("import sys\n");
    for (module, version) in modules {
        script.push_str(&format!(
            "import {module}\nv = getattr({module}, '__version__', None)\n\
             sys.exit(f'{module} {{v}} is installed, {version} is required') if v != '{version}' else None\n"
        ));
    }
    let problem = match Command::new(PYTHON).arg("-c").arg(&script).output() {
        Ok(out) if out.status.success() => return true,
        Ok(out) => String::from_utf8_lossy(&out.stderr).trim().to_owned(),
        Err(e) => format!("cannot run {PYTHON}: {e}"),
    };
    let wanted: Vec<String> = modules.iter().map(|(m, v)| format!("{m}=={v}")).collect();
    let reason = format!(
        "this interop test needs {} under {PYTHON} (tools/setup.sh installs them): {problem}",
        wanted.join(", ")
    );
    if std::env::var("NERVE_ALLOW_SKIP").as_deref() == Ok("1") {
        eprintln!("skipped (NERVE_ALLOW_SKIP=1): {reason}");
        return false;
    }
    panic!("{reason}");
}

/// A Python script running as a peer; killed and reaped on drop.
pub struct PythonPeer {
    child: Child,
    lines: Receiver<String>,
    stderr: Arc<Mutex<String>>,
}

impl PythonPeer {
    /// Runs `script` with `args`, reading its stdout line by line.
    pub fn spawn(script: &Path, args: &[String]) -> Self {
        let mut child = Command::new(PYTHON)
            .arg("-u")
            .arg(script)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {PYTHON} {}: {e}", script.display()));
        let (send, lines) = channel();
        let stdout = child.stdout.take().expect("piped stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if send.send(line).is_err() {
                    break;
                }
            }
        });
        let stderr = Arc::new(Mutex::new(String::new()));
        let mut pipe = child.stderr.take().expect("piped stderr");
        let sink = Arc::clone(&stderr);
        std::thread::spawn(move || {
            let mut text = String::new();
            let _ = pipe.read_to_string(&mut text);
            sink.lock().unwrap().push_str(&text);
        });
        Self {
            child,
            lines,
            stderr,
        }
    }

    /// The next line the peer prints; panics with its stderr when none comes in `timeout`.
    pub fn line(&mut self, timeout: Duration) -> String {
        match self.lines.recv_timeout(timeout) {
            Ok(line) => line,
            Err(RecvTimeoutError::Timeout) => self.fail("printed nothing in time"),
            Err(RecvTimeoutError::Disconnected) => self.fail("exited"),
        }
    }

    /// Waits for the peer to exit and checks it succeeded.
    pub fn finish(mut self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) if status.success() => return,
                Ok(Some(status)) => self.fail(&format!("exited with {status}")),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(10))
                }
                _ => self.fail("did not exit in time"),
            }
        }
    }

    fn fail(&mut self, what: &str) -> ! {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // Give the stderr reader a moment to collect the last words.
        std::thread::sleep(Duration::from_millis(50));
        panic!(
            "python peer {what}; its stderr:\n{}",
            self.stderr.lock().unwrap()
        );
    }
}

impl Drop for PythonPeer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_module_fails_with_the_reason_unless_skipping_is_allowed() {
        let modules = [("nerve_no_such_module", "1.0")];
        if std::env::var("NERVE_ALLOW_SKIP").as_deref() == Ok("1") {
            assert!(!require_python_modules(&modules));
            return;
        }
        let panic = std::panic::catch_unwind(|| require_python_modules(&modules)).unwrap_err();
        let message = panic.downcast_ref::<String>().unwrap();
        assert!(
            message.contains("needs nerve_no_such_module==1.0"),
            "{message}"
        );
        assert!(message.contains("No module named"), "{message}");
    }

    #[test]
    fn a_wrong_version_is_named() {
        if std::env::var("NERVE_ALLOW_SKIP").as_deref() == Ok("1") {
            return;
        }
        let panic = std::panic::catch_unwind(|| require_python_modules(&[("json", "0.0")]));
        let panic = panic.unwrap_err();
        let message = panic.downcast_ref::<String>().unwrap();
        assert!(
            message.contains("is installed, 0.0 is required"),
            "{message}"
        );
    }
}
