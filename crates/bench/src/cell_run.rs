//! The nerve side of a window: a variant of the cell written into the bench's directory,
//! run as a user runs it (`nerve run VARIANT.toml --out DIR --no-check`), and read back from
//! its recording, tick by tick, with the timestamps every sample carries; or timed as a whole
//! process, start-up and the outputs after the loop included.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

use nerve_config::{CellConfig, LoopMode, ProcessLoopConfig};
use nerve_ipc::{Fields, StateSample, TorqueSample, cdr, flags};
use nerve_report::recording::read_messages;

use nerve_report::{PlantStatus, Summary};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde::Serialize;

/// How the variant's processes wait for their input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waits {
    /// As the cell configures them.
    AsConfigured,
    /// configs/bench-spin.toml's: the plant spins for the torque on CPU 0 with the
    /// supervisor (sleep-polling every 200 us), the controller spins for the state on CPU 1.
    Spin,
    /// The plant and the controller block on iceoryx2 events, pinned as with `Spin`.
    Event,
    /// Event waits too, with the plant and the controller sharing CPU 0 and the supervisor
    /// on CPU 1: the state and the torque never cross CPUs.
    OneCpu,
}

/// One window's cell: the bench's cell with the loop set for the measurement.
#[derive(Debug, Clone)]
pub struct Variant {
    /// The file stem, e.g. `spin` or `rate-5000`.
    pub name: String,
    pub mode: LoopMode,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub waits: Waits,
    /// TOML appended to the variant (tables of its own, such as `[trajectory]`).
    pub extra: &'static str,
}

/// Writes `<dir>/<name>.toml`, extending the cell at `base_path` (`base`, loaded). A
/// deadline_miss safe stop would end the window early (the paper cell stops after 10
/// consecutive misses, and this VM stalls longer than that now and then), so the miss budget
/// and the heartbeat timeout are raised: the bench counts misses, it does not stop on them.
/// A process table it writes states every key, the cell's priority included (a table
/// without `priority` means normal scheduling).
pub fn write_variant(
    dir: &Path,
    base_path: &Path,
    base: &CellConfig,
    v: &Variant,
) -> Result<PathBuf, String> {
    let mode = match v.mode {
        LoopMode::Realtime => "realtime",
        LoopMode::Lockstep => "lockstep",
    };
    let mut text = format!(
        "# nerve bench: {}\nextends = {:?}\n\n[loop]\nmode = \"{mode}\"\nrate_hz = {:?}\n\
         duration_s = {:?}\n\n[plant]\nmax_missed_cycles = 1000000\n\n[supervisor]\n\
         heartbeat_timeout_ms = 1000.0\n",
        v.name,
        base_path.display().to_string(),
        v.rate_hz,
        v.duration_s
    );
    let t = &base.timing;
    let table = |text: &mut String, name: &str, wait: &str, cpu: usize, p: &ProcessLoopConfig| {
        text.push_str(&format!(
            "\n[loop.{name}]\nwait = \"{wait}\"\npoll_us = {:?}\ncpu = {cpu}\n",
            p.poll_us
        ));
        if let Some(priority) = p.priority {
            text.push_str(&format!("priority = {priority}\n"));
        }
    };
    // The plant and the supervisor share CPU 0, the controller has CPU 1 to itself: with
    // spin waits nothing else may share its CPU, and event waits are pinned alike so that
    // they compare with the raw ping-pong pinned the same way.
    // (wait, the controller's CPU, the supervisor's CPU); the plant runs on CPU 0.
    let pins = match v.waits {
        Waits::AsConfigured => None,
        Waits::Spin => Some(("spin", 1, 0)),
        Waits::Event => Some(("event", 1, 0)),
        Waits::OneCpu => Some(("event", 0, 1)),
    };
    if let Some((wait, controller_cpu, supervisor_cpu)) = pins {
        table(&mut text, "plant", wait, 0, &t.plant);
        table(&mut text, "controller", wait, controller_cpu, &t.controller);
        let supervisor = ProcessLoopConfig {
            poll_us: 200.0,
            ..t.supervisor.clone()
        };
        table(
            &mut text,
            "supervisor",
            "sleep",
            supervisor_cpu,
            &supervisor,
        );
    }
    text.push_str(v.extra);
    let path = dir.join(format!("{}.toml", v.name));
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// One tick of a realtime run, from its state, the next state and its torque.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    pub seq: u64,
    pub scheduled_ns: u64,
    pub wake_ns: u64,
    /// When the plant published the state.
    pub published_ns: u64,
    /// When the plant took this tick's torque; `None` when it did not (a miss).
    pub received_ns: Option<u64>,
    /// The plant counted a deadline miss for this tick.
    pub missed: bool,
    /// The controller's answer to this tick's state, if it sent one.
    pub torque: Option<Answer>,
}

/// The controller's side of a tick, from its torque sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    pub state_received_ns: u64,
    pub compute_ns: u64,
    pub published_ns: u64,
}

/// What one `nerve run` left.
#[derive(Debug)]
pub struct CellRun {
    /// The ticks after the handshake, up to the last one before the run's end.
    pub ticks: Vec<Tick>,
    /// Lockstep: when each state went out, in order.
    pub state_times_ns: Vec<u64>,
    pub plant: Option<PlantStatus>,
    /// Why the run did not end normally, if it did not.
    pub problem: Option<String>,
}

/// How a `nerve run` ended: its exit status, and the wall time from just before it was
/// started to its exit, which is what a user waits for.
struct Ended {
    status: ExitStatus,
    wall_s: f64,
    log_path: PathBuf,
}

impl Ended {
    /// Why the run did not end normally, if it did not.
    fn problem(&self) -> Option<String> {
        (!self.status.success()).then(|| {
            format!(
                "nerve run exited with {}; see {}",
                self.status,
                self.log_path.display()
            )
        })
    }
}

/// Runs `nerve run CELL --out DIR --namespace NS --no-check` (`nerve` is the executable),
/// its output in `DIR/nerve-run.log`, until it exits. The bench blocks in `wait`, so the exit
/// is seen when it happens; a watchdog thread kills a run that outlasts its patience.
fn start_and_wait(
    nerve: &Path,
    cell: &Path,
    dir: &Path,
    namespace: &str,
    duration_s: f64,
) -> Result<Ended, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let log_path = dir.join("nerve-run.log");
    let log =
        std::fs::File::create(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?;
    let err_log = log.try_clone().map_err(|e| e.to_string())?;
    // Start-up, the handshake, and the outputs after the loop (plots, the CSV) on top of
    // the run itself.
    let patience = Duration::from_secs_f64(duration_s * 2.0 + 60.0);
    let started = Instant::now();
    let mut child = Command::new(nerve)
        .arg("run")
        .arg(cell)
        .arg("--out")
        .arg(dir)
        .arg("--namespace")
        .arg(namespace)
        .arg("--no-check")
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err_log)
        .spawn()
        .map_err(|e| format!("cannot start nerve run: {e}"))?;
    let pid = Pid::from_raw(child.id() as i32);
    let (exited, exit_seen) = mpsc::channel::<()>();
    let watchdog = std::thread::spawn(move || {
        let late = exit_seen.recv_timeout(patience) == Err(RecvTimeoutError::Timeout);
        if late {
            let _ = kill(pid, Signal::SIGKILL);
        }
        late
    });
    let status = child.wait();
    let wall_s = started.elapsed().as_secs_f64();
    let _ = exited.send(());
    if watchdog.join().unwrap_or(false) {
        return Err(format!(
            "nerve run did not end within {patience:?} (see {})",
            log_path.display()
        ));
    }
    let status = match status {
        Ok(status) => status,
        Err(e) => {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("cannot wait for nerve run: {e}"));
        }
    };
    Ok(Ended {
        status,
        wall_s,
        log_path,
    })
}

/// Runs `nerve run` on `cell` (see [`start_and_wait`]) and reads the run directory back.
pub fn run(
    nerve: &Path,
    cell: &Path,
    dir: &Path,
    namespace: &str,
    duration_s: f64,
) -> Result<CellRun, String> {
    let ended = start_and_wait(nerve, cell, dir, namespace, duration_s)?;
    let plant = PlantStatus::read(dir);
    let mut problem = ended.problem();
    let (states, torques) = match recording(dir) {
        Ok(r) => r,
        Err(e) => return Err(problem.take().map_or(e.clone(), |p| format!("{p}; {e}"))),
    };
    Ok(CellRun {
        ticks: ticks(&states, &torques),
        state_times_ns: state_times(&states),
        plant,
        problem,
    })
}

/// When each state after the handshake went out, the last (the run's end) left out.
fn state_times(states: &[StateSample]) -> Vec<u64> {
    states
        .iter()
        .filter(|s| s.seq > 0 && s.flags & flags::END == 0)
        .map(|s| s.t_ns)
        .collect()
}

/// A whole `nerve run` as a user waits for it.
#[derive(Debug, Clone, Serialize)]
pub struct WholeRun {
    /// The cycles it ran, as its summary.json counts them.
    pub cycles: u64,
    /// From just before it was started to its exit.
    pub wall_s: f64,
    /// Of that, the loop: from the first state after the handshake to the last, as the
    /// recording has them (`None` when it cannot be read).
    pub loop_s: Option<f64>,
    /// Why it did not end normally, if it did not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
}

/// Runs `nerve run` on `cell` (see [`start_and_wait`]) and times the whole process; then,
/// the clock stopped, reads its summary.json and its recording's first and last states.
pub fn whole_run(
    nerve: &Path,
    cell: &Path,
    dir: &Path,
    namespace: &str,
    duration_s: f64,
) -> Result<WholeRun, String> {
    let ended = start_and_wait(nerve, cell, dir, namespace, duration_s)?;
    let problem = ended.problem();
    let path = dir.join("summary.json");
    let summary = std::fs::read_to_string(&path)
        .map_err(|e| e.to_string())
        .and_then(|text| Summary::from_json(&text).map_err(|e| e.to_string()))
        .map_err(|e| {
            let e = format!("{}: {e}", path.display());
            problem.clone().map_or(e.clone(), |p| format!("{p}; {e}"))
        })?;
    let loop_s = recording(dir).ok().and_then(|(states, _)| {
        let times = state_times(&states);
        Some((times.last()? - times.first()?) as f64 * 1e-9)
    });
    Ok(WholeRun {
        cycles: summary.cycles,
        wall_s: ended.wall_s,
        loop_s,
        problem,
    })
}

type Recording = (Vec<StateSample>, HashMap<u64, TorqueSample>);

/// The states in the order they went out and the torques by the seq they answer.
fn recording(dir: &Path) -> Result<Recording, String> {
    let path = dir.join("recording.mcap");
    let messages = read_messages(&path).map_err(|e| e.to_string())?;
    let mut states = Vec::new();
    let mut torques = HashMap::new();
    for m in &messages {
        if m.topic == StateSample::TOPIC {
            states.push(cdr::decode::<StateSample>(&m.data).map_err(|e| format!("state: {e}"))?);
        } else if m.topic == TorqueSample::TOPIC {
            let t = cdr::decode::<TorqueSample>(&m.data).map_err(|e| format!("torque: {e}"))?;
            torques.insert(t.seq, t);
        }
    }
    if states.is_empty() {
        return Err(format!("{}: no states recorded", path.display()));
    }
    Ok((states, torques))
}

/// Tick k from state k, state k + 1 (which carries tick k's round trip and the miss count
/// after it) and torque k. The handshake (tick 0) and the last sample are left out.
fn ticks(states: &[StateSample], torques: &HashMap<u64, TorqueSample>) -> Vec<Tick> {
    states
        .windows(2)
        .filter(|w| w[0].seq > 0 && w[1].seq == w[0].seq + 1 && w[0].flags & flags::END == 0)
        .filter(|w| w[0].wake_ns != 0)
        .map(|w| {
            let (s, next) = (&w[0], &w[1]);
            Tick {
                seq: s.seq,
                scheduled_ns: s.scheduled_ns,
                wake_ns: s.wake_ns,
                published_ns: s.t_ns,
                received_ns: (next.roundtrip_ns != 0).then(|| s.t_ns + next.roundtrip_ns),
                missed: next.misses > s.misses,
                torque: torques.get(&s.seq).map(|t| Answer {
                    state_received_ns: t.state_received_ns,
                    compute_ns: t.compute_ns,
                    published_ns: t.t_ns,
                }),
            }
        })
        .collect()
}

/// Per tick, when the controller's first answer to this state or a later one went out,
/// after the tick was due: how late the controller served it, the backlog after a stall
/// included (as the probe's thread measures its ticks). `None` past the last answer.
pub fn service_latencies(ticks: &[Tick]) -> Vec<Option<u64>> {
    let mut next_answer: Option<u64> = None;
    let mut out = vec![None; ticks.len()];
    for (i, t) in ticks.iter().enumerate().rev() {
        if let Some(a) = t.torque {
            next_answer = Some(next_answer.map_or(a.published_ns, |n| n.min(a.published_ns)));
        }
        out[i] = next_answer.map(|n| n.saturating_sub(t.scheduled_ns));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, misses: u64, roundtrip_ns: u64) -> StateSample {
        StateSample {
            seq,
            scheduled_ns: seq * 1000,
            wake_ns: seq * 1000 + 10,
            t_ns: seq * 1000 + 20,
            roundtrip_ns,
            misses,
            ..Default::default()
        }
    }

    fn torque(seq: u64, at: u64) -> TorqueSample {
        TorqueSample {
            seq,
            state_received_ns: at - 5,
            compute_ns: 2,
            t_ns: at,
            ..Default::default()
        }
    }

    #[test]
    fn a_tick_pairs_its_state_the_next_and_its_torque() {
        // Tick 1 answered (round trip 50 in state 2), tick 2 missed and never answered,
        // tick 3 answered; the handshake (0) and the last state (4) are no ticks.
        let states = [
            state(0, 0, 0),
            state(1, 0, 0),
            state(2, 0, 50),
            state(3, 1, 0),
            state(4, 1, 60),
        ];
        let torques: HashMap<u64, TorqueSample> = [torque(1, 1060), torque(3, 3070)]
            .into_iter()
            .map(|t| (t.seq, t))
            .collect();
        let t = ticks(&states, &torques);
        assert_eq!(t.iter().map(|t| t.seq).collect::<Vec<_>>(), [1, 2, 3]);
        assert_eq!(t[0].received_ns, Some(1070));
        assert!(!t[0].missed && t[1].missed && !t[2].missed);
        assert_eq!(t[1].torque, None);
        assert_eq!(t[2].received_ns, Some(3080));
        // Tick 2 was served by tick 3's answer, 1070 ns after it was due.
        assert_eq!(service_latencies(&t), [Some(60), Some(1070), Some(70)]);
    }
}
