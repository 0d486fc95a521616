//! What the three process subcommands share: command-line overrides, real-time set-up,
//! signal handling, the wait strategies, timeouts, and the allocation counter behind the
//! "no allocation per cycle" proof (nerve-alloc-count, installed in main.rs).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Args;
use nerve_config::{CellConfig, ConfigError, LoopMode, ProcessLoopConfig, WaitKind};
use nerve_ipc::CellIdentity;
use nerve_rt::{RtGuard, RtRequest, WaitStrategy, now_ns};

use crate::log::say;

pub use nerve_alloc_count::{AllocationCounter, CountingAllocator};
pub use nerve_report::write_json;

/// Cycles before a process starts counting its loop's allocations: iceoryx2 sets up its
/// connections lazily on the first samples.
pub const WARMUP_CYCLES: u64 = 10;

/// The overrides every process subcommand takes.
#[derive(Args, Debug, Clone)]
pub struct CellArgs {
    /// The cell config (TOML).
    pub cell: PathBuf,
    /// iceoryx2 namespace (default: `ipc.namespace`, else the cell's name).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Loop mode, realtime or lockstep (default: `loop.mode`).
    #[arg(long)]
    pub mode: Option<LoopMode>,
    /// Run length in seconds, or `until_stopped` (default: `loop.duration_s`).
    #[arg(long)]
    pub duration: Option<RunLength>,
}

/// `--duration`: seconds, or `until_stopped` (run until SIGTERM or Ctrl-C).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunLength(pub Option<f64>);

impl std::str::FromStr for RunLength {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s == "until_stopped" {
            return Ok(Self(None));
        }
        s.parse::<f64>()
            .map(|d| Self(Some(d)))
            .map_err(|_| format!("expected seconds or `until_stopped`, got `{s}`"))
    }
}

impl CellArgs {
    /// Loads the cell and applies the overrides (validated like the file's own values).
    pub fn load(&self) -> Result<CellConfig, String> {
        let mut cell = CellConfig::load(&self.cell).map_err(|e| e.to_string())?;
        if let Some(ns) = &self.namespace {
            cell.ipc.namespace = Some(ns.clone());
        }
        if let Some(mode) = self.mode {
            cell.timing.mode = mode;
        }
        if let Some(RunLength(d)) = self.duration {
            cell.timing.duration_s = d;
        }
        // The overrides get the file's own checks (ranges, the namespace's characters).
        cell.revalidate().map_err(|problems| {
            format!(
                "with the command-line overrides:\n{}",
                ConfigError::invalid(&self.cell, problems)
            )
        })?;
        let problems = crate::adapters::problems(&cell);
        if !problems.is_empty() {
            return Err(ConfigError::invalid(&self.cell, problems).to_string());
        }
        Ok(cell)
    }

    /// The cell for a real-time plant (`nerve plant`, `nerve run`): it must also have what
    /// the plant needs to run hardware safely.
    pub fn load_for_plant(&self) -> Result<CellConfig, String> {
        let cell = self.load()?;
        let problems = cell.realtime_plant_problems();
        if !problems.is_empty() {
            return Err(ConfigError::invalid(&self.cell, problems).to_string());
        }
        Ok(cell)
    }
}

/// The identity every service of the cell carries.
pub fn identity(cell: &CellConfig) -> CellIdentity {
    CellIdentity {
        name: cell.name.clone(),
        fingerprint: cell.loop_fingerprint(),
    }
}

/// Applies the process's real-time settings and prints what took effect. With
/// `loop.require_rt` any failure is an error.
pub fn setup_rt(
    cell: &CellConfig,
    process: &str,
    p: &ProcessLoopConfig,
) -> Result<RtGuard, String> {
    // Lockstep polls with sched_yield, which under SCHED_FIFO yields only to equal priorities:
    // three polling FIFO processes on two cores would starve the lowest. Lockstep is about
    // determinism, not latency, so it runs under normal scheduling.
    let lockstep = cell.timing.mode == LoopMode::Lockstep;
    let request = RtRequest {
        priority: if lockstep { None } else { p.priority },
        cpu: p.cpu,
        lock_memory: cell.timing.lock_memory,
        dma_latency: cell.timing.dma_latency,
    };
    let (report, guard) = nerve_rt::apply(&request);
    say!(process, "real-time set-up\n{report}");
    if cell.timing.require_rt && !report.all_applied() {
        let failed: Vec<String> = report
            .failures()
            .iter()
            .map(|(what, why)| format!("{what}: {why}"))
            .collect();
        return Err(format!(
            "loop.require_rt = true and the real-time set-up failed: {}",
            failed.join("; ")
        ));
    }
    Ok(guard)
}

/// Set on SIGINT or SIGTERM.
pub fn stop_flag() -> Result<Arc<AtomicBool>, String> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    ctrlc::set_handler(move || f.store(true, Ordering::SeqCst))
        .map_err(|e| format!("cannot install the signal handler: {e}"))?;
    Ok(flag)
}

pub fn stopped(flag: &AtomicBool) -> bool {
    flag.load(Ordering::Relaxed)
}

/// The process's wait: poll strategies from nerve-rt, or an iceoryx2 event.
#[derive(Clone, Copy, Debug)]
pub enum Wait {
    Poll(WaitStrategy),
    Event,
}

impl Wait {
    /// The process's configured wait. Lockstep has no clock to sleep on and every process
    /// waits on another in turn, so all poll with sched_yield: the peer gets the core at once.
    pub fn for_process(cell: &CellConfig, p: &ProcessLoopConfig) -> Self {
        if cell.timing.mode == LoopMode::Lockstep {
            return Wait::Poll(WaitStrategy::Yield);
        }
        Self::from_config(p)
    }

    pub fn from_config(p: &ProcessLoopConfig) -> Self {
        match p.wait {
            WaitKind::Spin => Wait::Poll(WaitStrategy::Spin),
            WaitKind::Sleep => Wait::Poll(WaitStrategy::Sleep {
                poll_ns: (p.poll_us * 1e3) as u64,
            }),
            WaitKind::Event => Wait::Event,
        }
    }

    /// Polls `poll` until it yields or `deadline_ns` passes; with `Event`, blocks on
    /// `wait_event(timeout)` between polls.
    pub fn until<T>(
        &self,
        deadline_ns: u64,
        mut poll: impl FnMut() -> Option<T>,
        mut wait_event: impl FnMut(Duration),
    ) -> Option<T> {
        match self {
            Wait::Poll(strategy) => strategy.wait_until(deadline_ns, poll),
            Wait::Event => loop {
                if let Some(v) = poll() {
                    return Some(v);
                }
                let now = now_ns();
                if now >= deadline_ns {
                    return None;
                }
                wait_event(Duration::from_nanos(deadline_ns - now));
            },
        }
    }
}

/// Seconds to nanoseconds, for validated values (a day at most: far from overflow).
pub fn secs_to_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

/// How long, once the run is going, a peer waits for the plant's next state before it
/// concludes the plant is gone: `supervisor.plant_timeout_ms`, in lockstep at least the
/// plant's own timeout (a lockstep tick may legitimately wait that long for its peers).
pub fn plant_timeout_ns(cell: &CellConfig) -> u64 {
    let timeout = secs_to_ns(cell.supervisor.plant_timeout_ms * 1e-3);
    if cell.timing.mode == LoopMode::Lockstep {
        timeout.max(secs_to_ns(cell.plant.lockstep_timeout_s))
    } else {
        timeout
    }
}

/// Whether `role` blocks on an iceoryx2 event (so its peer must notify it).
pub fn peer_blocks(cell: &CellConfig, role: nerve_ipc::Role) -> bool {
    let p = match role {
        nerve_ipc::Role::Plant => &cell.timing.plant,
        nerve_ipc::Role::Controller => &cell.timing.controller,
        nerve_ipc::Role::Supervisor => &cell.timing.supervisor,
    };
    matches!(Wait::for_process(cell, p), Wait::Event)
}

/// The process as a systemd service (a no-op outside systemd): `READY=1` once its
/// handshake with its peers is complete, `STATUS=` lines once a second and `WATCHDOG=1`
/// pings from a helper thread that reads what the loop publishes in atomics (the loop adds
/// no syscall), and `STOPPING=1` as soon as the loop ends.
pub struct Service {
    pub progress: Arc<nerve_rt::notify::LoopProgress>,
    watchdog: Option<nerve_rt::notify::Watchdog>,
    ready: bool,
}

impl Service {
    /// `status` makes the status line from the loop's figures.
    pub fn start(
        status: impl FnMut(&nerve_rt::notify::Progress) -> String + Send + 'static,
    ) -> Result<Self, String> {
        let progress = Arc::new(nerve_rt::notify::LoopProgress::new());
        let watchdog = nerve_rt::notify::Watchdog::from_env(progress.clone(), status)
            .map_err(|e| format!("cannot start the systemd watchdog: {e}"))?;
        Ok(Self {
            progress,
            watchdog: Some(watchdog),
            ready: false,
        })
    }

    /// The handshake is complete: once (later calls do nothing).
    pub fn ready(&mut self) {
        if !self.ready {
            self.ready = true;
            let _ = nerve_rt::notify::ready();
        }
    }

    /// The loop has ended: no more watchdog pings, and systemd hears STOPPING=1 before the
    /// outputs are written (which may take longer than the watchdog's timeout).
    pub fn stopping(&mut self) {
        if let Some(w) = self.watchdog.take() {
            w.stop();
        }
        let _ = nerve_rt::notify::stopping();
    }
}

#[cfg(test)]
mod tests {
    use super::RunLength;

    #[test]
    fn a_run_length_is_seconds_or_until_stopped() {
        assert_eq!("2.5".parse(), Ok(RunLength(Some(2.5))));
        assert_eq!("until_stopped".parse(), Ok(RunLength(None)));
        let bad: Result<RunLength, _> = "forever".parse();
        assert_eq!(
            bad,
            Err("expected seconds or `until_stopped`, got `forever`".to_owned())
        );
    }
}
