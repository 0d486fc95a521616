//! The nerve side of a window: a variant of the cell written into the bench's directory,
//! run as a user runs it (`nerve run VARIANT.toml --out DIR --no-check`), and read back from
//! its recording, tick by tick, with the timestamps every sample carries.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nerve_config::{CellConfig, LoopMode, ProcessLoopConfig};
use nerve_ipc::{Fields, StateSample, TorqueSample, cdr, flags};
use nerve_report::recording::read_messages;

use nerve_report::PlantStatus;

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

/// A child killed if the bench lets go of it still running (an error, Ctrl-C).
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Runs `nerve run CELL --out DIR --namespace NS --no-check` (`nerve` is the executable),
/// its output in `DIR/nerve-run.log`, and reads the run directory back.
pub fn run(
    nerve: &Path,
    cell: &Path,
    dir: &Path,
    namespace: &str,
    duration_s: f64,
) -> Result<CellRun, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let log_path = dir.join("nerve-run.log");
    let log =
        std::fs::File::create(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?;
    let err_log = log.try_clone().map_err(|e| e.to_string())?;
    let child = Command::new(nerve)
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
    let mut child = KillOnDrop(child);
    // Start-up, the handshake, and the outputs after the loop (plots, the CSV) on top of
    // the run itself.
    let patience = Duration::from_secs_f64(duration_s * 2.0 + 60.0);
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.0.try_wait().map_err(|e| e.to_string())? {
            break status;
        }
        if started.elapsed() > patience {
            return Err(format!(
                "nerve run did not end within {patience:?} (see {})",
                log_path.display()
            ));
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let plant = PlantStatus::read(dir);
    let mut problem = (!status.success())
        .then(|| format!("nerve run exited with {status}; see {}", log_path.display()));
    let (states, torques) = match recording(dir) {
        Ok(r) => r,
        Err(e) => return Err(problem.take().map_or(e.clone(), |p| format!("{p}; {e}"))),
    };
    Ok(CellRun {
        ticks: ticks(&states, &torques),
        state_times_ns: states
            .iter()
            .filter(|s| s.seq > 0 && s.flags & flags::END == 0)
            .map(|s| s.t_ns)
            .collect(),
        plant,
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
