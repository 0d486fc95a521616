//! `nerve run CELL.toml`: the three processes of a cell, started, watched and ended in order.
//!
//! Children are this same binary (`nerve supervisor|controller|plant`) with the same
//! overrides and one run directory. Ctrl-C and SIGTERM are forwarded to the plant, the clock
//! master, which ends the run with a final sample the others follow; whatever is still running
//! after a grace period is terminated, then killed. Exit 0 for a normal end, 2 for a safe
//! stop, 1 for errors.

use std::io::{BufRead, BufReader, IsTerminal, Read, Write};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use nerve_report::{PlantStatus, Summary, create_run_dir, remove_previous_run};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::common::{CellArgs, plant_timeout_ns, stop_flag, stopped};

/// A child process that is killed if this one lets go of it.
struct Guarded {
    name: &'static str,
    child: Child,
    status: Option<std::process::ExitStatus>,
}

impl Guarded {
    fn poll(&mut self) -> bool {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status.is_some()
    }

    fn signal(&self, sig: Signal) {
        if self.status.is_none() {
            let _ = kill(Pid::from_raw(self.child.id() as i32), sig);
        }
    }

    /// Waits up to `patience` for the child to exit.
    fn wait_for(&mut self, patience: Duration) -> bool {
        let until = Instant::now() + patience;
        while !self.poll() {
            if Instant::now() > until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        true
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        if !self.poll() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The files of a run that the next run into the same directory must not find: what
/// `nerve run` and the supervisor read back, and what a run may not write again (the flight
/// record without a safe stop, can.log without drives, the time series and plots of a run
/// that ends before its trace has a row).
const PREVIOUS_RUN_FILES: &[&str] = &[
    "progress.json",
    "summary.json",
    "plant-status.json",
    "controller-status.json",
    "supervisor-status.json",
    "drive-sim-status.json",
    "flight-recorder.mcap",
    "can.log",
    "timeseries.csv",
    "tracking.png",
    "error.png",
    "estimates.png",
    "latency.png",
];

/// How long `nerve run` measures wake-ups before it starts (unless `--no-check`).
const CHECK_S: f64 = 1.0;

/// How long `nerve run` waits for the supervisor to write the run's outputs after the plant
/// ended before it terminates it.
const SUPERVISOR_OUTPUTS_PATIENCE: Duration = Duration::from_secs(120);

pub fn run(args: &CellArgs, out: Option<&Path>, no_check: bool) -> Result<ExitCode, String> {
    let cell = args.load_for_plant()?;
    // Before arming: can this machine hold the cell's deadlines? A warning, not a refusal
    // (`nerve doctor` is the tool that decides); lockstep has no deadlines to hold.
    if cell.timing.mode == nerve_config::LoopMode::Realtime {
        let assessment = nerve_rt::probe::assess(
            &crate::doctor::request(&cell),
            (!no_check).then_some(CHECK_S),
        );
        if assessment.stall_exceeds_miss_budget() || !assessment.can_run() {
            eprintln!("nerve run: warning: {}", assessment.one_line());
        }
    }
    let dir = create_run_dir(out, Path::new(&cell.output.dir), &cell.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    // A directory named with --out may hold an earlier run: its status files and summary
    // would be read as this run's (the status line, the report below) and its recording
    // segments taken into this run's time series.
    let removed = remove_previous_run(&dir, PREVIOUS_RUN_FILES, true)
        .map_err(|e| format!("cannot clear {} of the previous run: {e}", dir.display()))?;
    if !removed.is_empty() {
        eprintln!(
            "nerve run: {} held an earlier run; removed its {}",
            dir.display(),
            removed.join(", ")
        );
    }
    let ns = cell.namespace();
    let stop = stop_flag()?;
    let exe =
        std::env::current_exe().map_err(|e| format!("cannot find the nerve executable: {e}"))?;
    let console = Console::new(&cell);
    let spawn = |name: &'static str, with_out: bool| -> Result<Guarded, String> {
        let mut cmd = Command::new(&exe);
        cmd.arg(name).arg(&args.cell).arg("--namespace").arg(&ns);
        if let Some(d) = cell.timing.duration_s {
            cmd.arg("--duration").arg(d.to_string());
        }
        cmd.arg("--mode").arg(cell.timing.mode.name());
        if with_out {
            cmd.arg("--out").arg(&dir);
        }
        cmd.stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // systemd's notify socket is nerve run's, not its children's: a child that answered
        // on it would speak for the whole service.
        for var in ["NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"] {
            cmd.env_remove(var);
        }
        // A group of its own: Ctrl-C in the terminal reaches nerve run only, which ends the
        // run through the plant; the others must not stop before the plant's last sample.
        cmd.process_group(0);
        let mut child = cmd
            .spawn()
            .map_err(|e| format!("cannot start nerve {name}: {e}"))?;
        console.forward(name, child.stdout.take());
        console.forward(name, child.stderr.take());
        Ok(Guarded {
            name,
            child,
            status: None,
        })
    };
    console.line(&format!(
        "nerve run: {} ({}, {} at {} Hz), namespace {ns}, run directory {}",
        cell.name,
        cell.timing.mode,
        cell.timing
            .duration_s
            .map_or("until stopped".to_owned(), |d| format!("{d} s")),
        cell.timing.rate_hz,
        dir.display()
    ));
    let mut supervisor = spawn("supervisor", true)?;
    let mut controller = spawn("controller", true)?;
    // A script is played through the command stream, as a client would send it: every
    // command queued for its tick before the plant starts the clock.
    let mut script = if cell.commands.script.is_empty() {
        None
    } else {
        let client = play_script(&cell).map_err(|e| format!("the script: {e}"))?;
        console.line(&format!(
            "nerve run: script of {} commands queued for their ticks (client {:016x})",
            cell.commands.script.len(),
            client.id()
        ));
        Some(client)
    };
    // Simulated drives stand in for the hardware; the plant waits for their boot-ups.
    let mut drive_sim = if cell.drive_sim.enabled {
        Some(spawn("drive-sim", true)?)
    } else {
        None
    };
    let mut plant = spawn("plant", true)?;

    // Watch: the plant ends the run; a signal is forwarded to it.
    let mut forwarded = false;
    let mut next_status = Instant::now();
    while !plant.poll() {
        if stopped(&stop) && !forwarded {
            console.line("nerve run: stopping (signal forwarded to the plant)");
            plant.signal(Signal::SIGTERM);
            forwarded = true;
        }
        if Instant::now() >= next_status {
            console.status(crate::progress::read(&dir));
            next_status += Duration::from_secs(1);
        }
        // The script's client keeps control for the whole run.
        if let Some(c) = script.as_mut() {
            let _ = c.keep_alive();
        }
        // Peers that die are the plant's business: it safe-stops (or times out at start).
        std::thread::sleep(Duration::from_millis(20));
    }
    // The others follow the plant's last sample; give them time, then insist. A plant that
    // failed sent no last sample: the others notice its silence within the plant timeout
    // and leave their reports (the supervisor records plant_silent).
    let plant_failed = !matches!(plant.status.and_then(|s| s.code()), Some(0) | Some(2));
    let patience = if plant_failed {
        Duration::from_nanos(plant_timeout_ns(&cell)) + Duration::from_secs(5)
    } else {
        Duration::from_secs(10)
    };
    for child in [&mut supervisor, &mut controller] {
        // The supervisor's last work is the run's outputs: the time series, plots and model
        // error of the last minute rebuilt from the recording, then summary.json. A debug
        // build on a loaded 2-vCPU machine took over 12 s for a minute at 1 kHz, and a
        // supervisor cut short by SIGTERM left the periodic summary without model_error.
        // After a plant that failed the supervisor is waiting out its plant timeout (or the
        // start timeout) first: the shorter patience stands.
        let patience = if child.name == "supervisor" && !plant_failed {
            patience.max(SUPERVISOR_OUTPUTS_PATIENCE)
        } else {
            patience
        };
        if !child.wait_for(patience) {
            console.line(&format!(
                "nerve run: {} did not end; terminating it",
                child.name
            ));
            child.signal(Signal::SIGTERM);
            if !child.wait_for(Duration::from_secs(2)) {
                let _ = child.child.kill();
                child.poll();
            }
        }
    }

    // The simulated drives outlive the run: without the plant they keep the arm where their
    // own reaction brought it. After a plant that failed, give that reaction (the drives'
    // heartbeat consumer, then their quick stop) time to play out before they report.
    if let Some(drives) = &mut drive_sim {
        if plant_failed {
            let consumer_ms = cell
                .plant
                .cia402
                .as_ref()
                .map_or(0, |c| c.drive_consumer_ms);
            std::thread::sleep(Duration::from_millis(u64::from(consumer_ms) + 500));
        }
        drives.signal(Signal::SIGTERM);
        if !drives.wait_for(Duration::from_secs(5)) {
            let _ = drives.child.kill();
            drives.poll();
        }
    }

    // Every child has ended: their last lines are through once their pipes close.
    console.finish();
    let summary: Option<Summary> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|s| Summary::from_json(&s).ok());
    let plant_status = PlantStatus::read(&dir);
    match &summary {
        Some(s) => print_run_summary(s, &dir),
        None => eprintln!(
            "nerve run: the supervisor wrote no summary (it {})",
            how_it_ended(supervisor.status)
        ),
    }
    if plant_failed {
        println!(
            "  plant           {} without ending the run (its error is above)",
            how_it_ended(plant.status)
        );
    }
    if let Some(h) = plant_status.as_ref().map(|p| &p.health)
        && !h.unused_frames.is_empty()
    {
        let kinds: Vec<String> = h
            .unused_frames
            .iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        let joints: Vec<String> = h
            .unused_frames_by_joint
            .iter()
            .enumerate()
            .map(|(j, n)| format!("joint {}: {n}", j + 1))
            .collect();
        println!(
            "  frames not used {} ({})",
            kinds.join(", "),
            joints.join(", ")
        );
    }
    if let Some(h) = plant_status.as_ref().map(|p| &p.health) {
        if h.sync_answer_us_by_joint.iter().any(Option::is_some) {
            let joints: Vec<String> = h
                .sync_answer_us_by_joint
                .iter()
                .enumerate()
                .filter_map(|(j, a)| {
                    let a = a.as_ref()?;
                    Some(format!(
                        "joint {}: median {} us, worst {} us",
                        j + 1,
                        a.median_us,
                        a.worst_us
                    ))
                })
                .collect();
            println!(
                "  SYNC answers    {} (the start's probe, SYNC to the last TPDO)",
                joints.join(", ")
            );
        }
        if !h.brake_by_joint.is_empty() {
            let joints: Vec<String> = h
                .brake_by_joint
                .iter()
                .enumerate()
                .map(|(j, b)| {
                    let moved = b
                        .moved_rad
                        .map_or("not measured".into(), |m| format!("moved {m:.4} rad"));
                    let verdict = match (b.holding_brake, b.failed) {
                        (true, false) => "brake held",
                        (true, true) => "BRAKE DID NOT HOLD",
                        (false, _) => "no brake",
                    };
                    format!("joint {}: {verdict}, {moved}", j + 1)
                })
                .collect();
            println!(
                "  brakes          {} (drives disabled, at the end)",
                joints.join(", ")
            );
        }
        for (what, counts) in [
            ("late TPDOs     ", &h.late_tpdos_by_joint),
            ("stale TPDOs    ", &h.stale_tpdos_by_joint),
        ] {
            if counts.iter().any(|&n| n > 0) {
                let joints: Vec<String> = counts
                    .iter()
                    .enumerate()
                    .map(|(j, n)| format!("joint {}: {n}", j + 1))
                    .collect();
                println!(
                    "  {what} {} (answers to an earlier SYNC, never taken as this tick's)",
                    joints.join(", ")
                );
            }
        }
        if h.emcy_warnings_by_joint.iter().any(|&n| n > 0) {
            let joints: Vec<String> = h
                .emcy_warnings_by_joint
                .iter()
                .enumerate()
                .map(|(j, n)| {
                    let last = h.last_emcy_warning_by_joint.get(j).copied().flatten();
                    let active = h
                        .emcy_warning_active_by_joint
                        .get(j)
                        .copied()
                        .unwrap_or(false);
                    match last {
                        Some(code) => format!(
                            "joint {}: {n} (last {code:#06x}, {})",
                            j + 1,
                            if active { "still standing" } else { "cleared" }
                        ),
                        None => format!("joint {}: {n}", j + 1),
                    }
                })
                .collect();
            println!(
                "  EMCY warnings   {} (the drives went on: no fault in their statuswords)",
                joints.join(", ")
            );
        }
        if let Some(line) = status_bits_line(&h.status_bits_by_joint) {
            println!("  statusword      {line}");
        }
    }
    let plant_stop = plant_status.as_ref().and_then(|p| p.safe_stop.as_ref());
    if let Some(stop) = plant_stop
        && summary.as_ref().is_none_or(|s| s.safe_stop.is_none())
    {
        println!(
            "  SAFE STOP       {} at seq {} (reported by the plant): {}",
            stop.reason, stop.seq, stop.detail
        );
    }
    let safe_stop = summary.as_ref().is_some_and(|s| s.safe_stop.is_some()) || plant_stop.is_some();
    let failed = summary
        .as_ref()
        .is_none_or(|s| s.error.is_some() && s.safe_stop.is_none())
        || (plant_failed && !safe_stop);
    Ok(if safe_stop {
        ExitCode::from(2)
    } else if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// What the drives' statusword bits said while they were commanded (CiA 402 7 warning, 9
/// remote, 11 internal limit, 12 follows the command), when any of it is worth a line.
fn status_bits_line(bits: &[nerve_report::StatusBitsReport]) -> Option<String> {
    let worth = |b: &nerve_report::StatusBitsReport| {
        b.cycles > 0 && (b.warning + b.not_remote + b.internal_limit > 0 || !b.follows_reported)
    };
    if !bits.iter().any(worth) {
        return None;
    }
    let joints: Vec<String> = bits
        .iter()
        .enumerate()
        .filter(|(_, b)| worth(b))
        .map(|(j, b)| {
            let mut said = Vec::new();
            for (n, what) in [
                (b.warning, "warning (bit 7)"),
                (b.not_remote, "not remote (bit 9 clear)"),
                (b.internal_limit, "internal limit (bit 11)"),
            ] {
                if n > 0 {
                    said.push(format!("{what} {n}"));
                }
            }
            if !b.follows_reported {
                said.push("never set bit 12 (follows the command): not judged by it".into());
            }
            format!(
                "joint {}: {} of {} cycles",
                j + 1,
                said.join(", "),
                b.cycles
            )
        })
        .collect();
    Some(joints.join("; "))
}

/// Joins the cell's command broker (waiting for it to come up), claims control and queues
/// every scripted command for its tick.
fn play_script(cell: &nerve_config::CellConfig) -> Result<nerve_client::Client, String> {
    use nerve_client::{Client, Error, MoveOptions};
    let until = Instant::now() + Duration::from_secs_f64(cell.timing.start_timeout_s);
    let mut client = loop {
        match Client::connect_cell(cell, "nerve-run-script") {
            Ok(c) => break c,
            Err(Error::NoCell { .. }) if Instant::now() < until => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => return Err(e.to_string()),
        }
    };
    client
        .claim(Duration::from_secs(2))
        .map_err(|e| e.to_string())?;
    for s in nerve_motion::script(cell) {
        let points: Vec<&[f64]> = if s.count == 0 {
            Vec::new()
        } else {
            s.values.chunks(s.count).collect()
        };
        let space = match s.space {
            nerve_motion::RequestSpace::Joint => 0,
            nerve_motion::RequestSpace::Task => 1,
        };
        let options = MoveOptions {
            velocity_scaling: s.scaling.velocity,
            acceleration_scaling: s.scaling.acceleration,
        };
        client
            .scheduled(s.kind, space, &points, options, s.tick)
            .map_err(|e| format!("{} at tick {}: {e}", s.kind.name(), s.tick))?;
    }
    Ok(client)
}

fn print_run_summary(s: &Summary, dir: &Path) {
    let unit = if s.tracking.space == "task" {
        "m"
    } else {
        "rad"
    };
    println!(
        "{} ({}, {}): {} cycles at {} Hz",
        s.cell, s.controller, s.mode, s.cycles, s.rate_hz
    );
    let t = &s.tracking;
    // A run whose plant never ticked has no tracking error to speak of.
    let measured = |v: f64| (s.cycles > 0).then_some(v);
    println!(
        "  tracking error  rms {}   second half {}   max {}",
        nerve_report::metrics::format_metric(measured(t.rms), unit),
        nerve_report::metrics::format_metric(t.rms_second_half.filter(|_| s.cycles > 0), unit),
        nerve_report::metrics::format_metric(measured(t.max), unit),
    );
    for (name, h) in s.timing.iter().flatten() {
        let us = |ns: u64| ns as f64 / 1e3;
        println!(
            "  {name:<18} p50 {:8.1} us  p99 {:8.1} us  p99.9 {:8.1} us  max {:9.1} us  ({} samples)",
            us(h.p50_ns),
            us(h.p99_ns),
            us(h.p999_ns),
            us(h.max_ns),
            h.count
        );
    }
    println!(
        "  deadline misses {}   overruns {}",
        s.deadline_misses.unwrap_or(0),
        s.overruns.unwrap_or(0)
    );
    if let Some(samples) = &s.samples {
        for (name, c) in [
            ("state", &samples.state),
            ("torque", &samples.torque),
            ("telemetry", &samples.telemetry),
        ] {
            println!(
                "  {name:<15} published {} received {} lost {}{}",
                c.published,
                c.received,
                c.lost,
                if c.rejected > 0 {
                    format!(" rejected {}", c.rejected)
                } else {
                    String::new()
                }
            );
        }
    }
    if let Some(h) = &s.plant_health
        && h.status != "ok"
    {
        println!(
            "  plant health    {} ({} incomplete measurements, {} transport errors)",
            h.status, h.incomplete_measurements, h.transport_errors
        );
    }
    if let Some(st) = &s.safe_stop {
        println!(
            "  SAFE STOP       {} at seq {} (t = {} s): {}",
            st.reason, st.seq, st.t_s, st.detail
        );
    }
    if let Some(e) = &s.error {
        println!("  error           {e}");
    }
    println!("  run directory   {}", dir.display());
}

/// What `nerve run` prints while the run goes on: its children's lines, whole and prefixed
/// with their name, and one status line, redrawn in place on a terminal and printed once a
/// second otherwise.
#[derive(Clone)]
struct Console {
    bar: Option<ProgressBar>,
    /// Run length (s), for the status line; `None` when it runs until stopped.
    total_s: Option<f64>,
    unit: &'static str,
    bound: Option<f64>,
    readers: Arc<std::sync::Mutex<Vec<std::thread::JoinHandle<()>>>>,
}

impl Console {
    fn new(cell: &nerve_config::CellConfig) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new_spinner();
            bar.set_style(
                ProgressStyle::with_template("{spinner} {msg}").expect("a valid template"),
            );
            bar.enable_steady_tick(Duration::from_millis(250));
            bar
        });
        Self {
            bar,
            total_s: cell.timing.duration_s,
            unit: match cell.controller.space {
                nerve_config::Space::Task => "m",
                nerve_config::Space::Joint => "rad",
            },
            bound: cell.supervisor.max_tracking_error,
            readers: Arc::default(),
        }
    }

    /// One whole line to stderr (above the status line on a terminal).
    fn line(&self, text: &str) {
        match &self.bar {
            Some(bar) => bar.println(text),
            None => {
                let _ = std::io::stderr()
                    .lock()
                    .write_all(format!("{text}\n").as_bytes());
            }
        }
    }

    /// Forwards a child's pipe line by line, each prefixed with `nerve <name>: ` unless it
    /// already is; the supervisor's own progress lines give way to the status line.
    fn forward(&self, name: &'static str, pipe: Option<impl Read + Send + 'static>) {
        let Some(pipe) = pipe else {
            return;
        };
        let console = self.clone();
        let reader = std::thread::spawn(move || {
            let prefix = format!("nerve {name}: ");
            let progress = format!("{prefix}{}", crate::supervisor::PROGRESS);
            let mut lines = BufReader::new(pipe);
            let mut buf = Vec::new();
            while lines.read_until(b'\n', &mut buf).is_ok_and(|n| n > 0) {
                let text = String::from_utf8_lossy(&buf);
                let text = text.trim_end_matches(['\n', '\r']);
                if !text.starts_with(&progress) {
                    if text.starts_with(&prefix) {
                        console.line(text);
                    } else {
                        console.line(&format!("{prefix}{text}"));
                    }
                }
                buf.clear();
            }
        });
        self.readers.lock().expect("not poisoned").push(reader);
    }

    /// The status line from the supervisor's latest progress.
    fn status(&self, live: Option<crate::progress::Live>) {
        let Some(p) = live else {
            return;
        };
        let text = format!(
            "{:6.1} / {}  {} cycles  {} misses  {} overruns  |e| {:.3e} {u} (worst {:.3e}{}){}",
            p.t_s,
            self.total_s
                .map_or("until stopped".to_owned(), |t| format!("{t} s")),
            p.cycles,
            p.deadline_misses,
            p.overruns,
            p.error,
            p.worst_error,
            self.bound
                .map(|b| format!(", bound {b:.3e} {}", self.unit))
                .unwrap_or_default(),
            if p.safe_stop { "  SAFE STOP" } else { "" },
            u = self.unit,
        );
        match &self.bar {
            Some(bar) => bar.set_message(text),
            None => self.line(&format!("nerve run: {text}")),
        }
    }

    /// Waits for the children's pipes to close (their last lines printed) and removes the
    /// status line.
    fn finish(&self) {
        let readers = std::mem::take(&mut *self.readers.lock().expect("not poisoned"));
        for r in readers {
            let _ = r.join();
        }
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// "exited with status 1", "was killed by signal 9", for a child's report.
fn how_it_ended(status: Option<std::process::ExitStatus>) -> String {
    use std::os::unix::process::ExitStatusExt;
    match status {
        None => "did not end".to_owned(),
        Some(s) => match (s.code(), s.signal()) {
            (Some(code), _) => format!("exited with status {code}"),
            (None, Some(signal)) => format!("was killed by signal {signal}"),
            (None, None) => format!("ended ({s})"),
        },
    }
}
