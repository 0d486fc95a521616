//! `nerve bench` as a library: the real-time loop's latency and throughput, every figure
//! beside a baseline measured in the same run, on the same machine, in the same minutes.
//!
//! A figure of nerve alone says little on a machine whose host stalls its vCPUs for tens of
//! milliseconds several times a minute: what it can say is how far nerve is from what the
//! machine allows. So each figure sets nerve's own processes beside a baseline that does the
//! least the same job needs, and alternates short windows of the two, the order flipped every
//! round, so that both sides see the same bursts of the host. nerve's side is the cell as a
//! user runs it: `nerve run` (the executable the caller names, [`Setup::nerve`]) on a variant
//! of the cell written into the bench's directory, read back tick by tick from its recording,
//! with the timestamps every sample carries (`cell_run`). The baselines (`baseline`) run on
//! threads of this process: the doctor's wake-up thread (`nerve_rt::probe`, at the plant's
//! priority and CPU, for the request the caller builds from the cell, [`Setup::probe`]),
//! cyclictest when installed, and raw iceoryx2 ping-pongs of nerve's own samples
//! (`nerve_ipc::pingpong`: no cell identity, no loop), periodic and in lockstep.
//!
//! The figures, in groups ([`Group`], each its own windows):
//!
//! - `cell`, the cell as configured: the plant's wake-up latency against the doctor's
//!   thread and cyclictest (p99); its deadline misses per 10 000 cycles against the
//!   baselines' wake-ups later than the deadline budget; and the misses of the same cell
//!   with its plant and controller on one CPU (event waits), against the same baselines;
//! - `spin` and `event`: the state -> torque round trip minus the controller's compute,
//!   with spin waits (configs/bench-spin.toml's) and with event waits, plant on CPU 0 and
//!   controller on CPU 1, against the raw ping-pong waiting the same way on the same CPUs
//!   (p50; with events both iceoryx2's own wait and nerve's ppoll on its descriptor);
//! - `lockstep`: cycles per second in a window inside the loop (from the recorded states'
//!   times) against a raw lockstep ping-pong of the same four messages (state to the
//!   controller and the supervisor, torque, verdict); and the whole `nerve run --mode
//!   lockstep` process a user waits for, timed from its start to its exit at two lengths
//!   (`--process-seconds`, 6 and 60 s simulated), whose difference gives the marginal cycles
//!   per second (start-up and every fixed cost cancelled), beside the window's rate;
//! - `rates`: the highest of 1, 2, 5 and 10 kHz the cell holds without a miss for
//!   `--rate-seconds`, and the highest the doctor's thread wakes within the budget;
//! - `commands`: a servo target at 250 Hz from a client's publish to the command broker's
//!   receipt, and on to the loop's take, from a Rust and a Python client servoing the cell
//!   as it holds its pose, against a raw iceoryx2 one-way stream of the same samples waited
//!   for as the broker waits (p50 and p99, reported: `commands`).
//!
//! Each figure is a ratio against a goal, met only when it holds against every baseline that
//! measured something (`report` makes the rows). The realtime groups also take the cycle
//! apart from the samples' timestamps (`decompose`: plant wake, plant publish, controller
//! wake, compute, controller publish, plant receive) and attribute every miss, so that a
//! missed goal says where its time went. A baseline that cannot run (no cyclictest, a refused
//! SCHED_FIFO) is named in its row, never a failure of the bench.
//!
//! Into the run directory: `bench.json` (every figure, window and count), `table.md` (what
//! [`run`] returns, for the caller to print), per figure a directory with one HdrHistogram
//! interval log per side (one interval per window, `series`) and `latency.png`, the
//! variants' cells under `cells/` and their run directories under `runs/`.
//!
//! The command line is the caller's (the `nerve` binary's `bench` subcommand): [`Options`]
//! are its options as given, [`Plan`] what they come to; nothing here parses arguments.

mod baseline;
mod cell_run;
mod commands;
mod decompose;
mod groups;
mod report;
mod series;

use std::path::{Path, PathBuf};
use std::time::Instant;

use nerve_config::{CellConfig, LoopMode};
use nerve_rt::probe::Request;
use serde::Serialize;
use serde_json::json;

use cell_run::{CellRun, Variant, Waits, WholeRun};
use decompose::DecompositionReport;
use report::{Machine, Row, decomposition_text, grouped, us};
use series::Series;

/// The groups of figures, each its own windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    Cell,
    Spin,
    Event,
    Lockstep,
    Rates,
    Commands,
}

impl Group {
    /// Every group, in the order they run.
    pub const ALL: [Group; 6] = [
        Group::Cell,
        Group::Spin,
        Group::Event,
        Group::Lockstep,
        Group::Rates,
        Group::Commands,
    ];

    /// The group's name, as `--only` and bench.json spell it.
    pub fn name(self) -> &'static str {
        match self {
            Group::Cell => "cell",
            Group::Spin => "spin",
            Group::Event => "event",
            Group::Lockstep => "lockstep",
            Group::Rates => "rates",
            Group::Commands => "commands",
        }
    }

    /// What the group measures, in a few words (the command's help).
    pub fn about(self) -> &'static str {
        match self {
            Group::Cell => "Wake-up latency and deadline misses of the cell as configured",
            Group::Spin => "Round trip with spin waits",
            Group::Event => "Round trip with event waits",
            Group::Lockstep => "Lockstep cycles per second",
            Group::Rates => "Highest sustained rate",
            Group::Commands => "Command path from a Rust and a Python client",
        }
    }
}

/// The rates of the sustained-rate figure, and the names of their series.
const RATES_HZ: [f64; 4] = [1000.0, 2000.0, 5000.0, 10000.0];
const RATE_NERVE: [&str; 4] = ["nerve_1khz", "nerve_2khz", "nerve_5khz", "nerve_10khz"];
const RATE_PROBE: [&str; 4] = ["probe_1khz", "probe_2khz", "probe_5khz", "probe_10khz"];

/// The longest window accepted (a window's samples are kept in memory).
const MAX_WINDOW_S: f64 = 600.0;

/// The longest simulated length of a whole lockstep process: an hour.
const MAX_PROCESS_S: f64 = 3600.0;

/// The bench's options as the user gave them (`None`, empty: the default); the messages of
/// [`Plan::new`] name them as the command line does.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// `--seconds`: the length of each window.
    pub seconds: Option<f64>,
    /// `--rounds`: windows per side of each figure.
    pub rounds: Option<u32>,
    /// `--rate-seconds`: the length of each window of the sustained-rate figure.
    pub rate_seconds: Option<f64>,
    /// `--lockstep-cycles`: the cycles of each lockstep window.
    pub lockstep_cycles: Option<u64>,
    /// `--process-seconds`: the simulated lengths, shorter first, of the two whole
    /// `nerve run --mode lockstep` processes of the lockstep group (empty: the default).
    pub process_seconds: Vec<f64>,
    /// `--quick`: the short defaults.
    pub quick: bool,
    /// `--only`: these groups (empty: all).
    pub only: Vec<Group>,
}

/// What the options come to.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    seconds: f64,
    rounds: u32,
    rate_seconds: f64,
    lockstep_cycles: u64,
    /// The simulated lengths of the two whole lockstep processes, shorter first.
    process_seconds: [f64; 2],
    groups: Vec<Group>,
}

impl Plan {
    /// The defaults filled in (`quick`: one 1 s window each, 5000 lockstep cycles, whole
    /// lockstep processes of 1 and 5 s) and every value checked against its range.
    pub fn new(a: &Options) -> Result<Self, String> {
        let (seconds, rounds, rate_seconds, cycles, process) = if a.quick {
            (1.0, 1, 1.0, 5_000, [1.0, 5.0])
        } else {
            (5.0, 3, 10.0, 100_000, [6.0, 60.0])
        };
        let process_seconds = match a.process_seconds[..] {
            [] => process,
            [short, long]
                if short < long
                    && [short, long]
                        .iter()
                        .all(|s| (0.1..=MAX_PROCESS_S).contains(s)) =>
            {
                [short, long]
            }
            ref other => {
                return Err(format!(
                    "--process-seconds must be two lengths, the shorter first, each 0.1 to \
                     {MAX_PROCESS_S} seconds, got {other:?}"
                ));
            }
        };
        let plan = Plan {
            seconds: a.seconds.unwrap_or(seconds),
            rounds: a.rounds.unwrap_or(rounds),
            rate_seconds: a.rate_seconds.unwrap_or(rate_seconds),
            lockstep_cycles: a.lockstep_cycles.unwrap_or(cycles),
            process_seconds,
            groups: if a.only.is_empty() {
                Group::ALL.to_vec()
            } else {
                Group::ALL
                    .into_iter()
                    .filter(|g| a.only.contains(g))
                    .collect()
            },
        };
        for (name, v) in [
            ("--seconds", plan.seconds),
            ("--rate-seconds", plan.rate_seconds),
        ] {
            if !(0.1..=MAX_WINDOW_S).contains(&v) {
                return Err(format!(
                    "{name} must be 0.1 to {MAX_WINDOW_S} seconds, got {v}"
                ));
            }
        }
        if !(1..=100).contains(&plan.rounds) {
            return Err(format!("--rounds must be 1 to 100, got {}", plan.rounds));
        }
        if !(100..=10_000_000).contains(&plan.lockstep_cycles) {
            return Err(format!(
                "--lockstep-cycles must be 100 to 10 000 000, got {}",
                plan.lockstep_cycles
            ));
        }
        Ok(plan)
    }

    /// Windows in all, for the progress lines.
    fn windows(&self, cyclictest: bool) -> usize {
        let r = self.rounds as usize;
        self.groups
            .iter()
            .map(|g| match g {
                Group::Cell => r * if cyclictest { 4 } else { 3 },
                Group::Spin => r * 2,
                // The window inside the loop, the raw ping-pong, the two whole processes.
                Group::Lockstep => r * 4,
                Group::Event => r * 3,
                Group::Rates => RATES_HZ.len() * 2,
                // The cell with both clients, the raw one-way stream.
                Group::Commands => r * 2,
            })
            .sum()
    }
}

/// One window, as bench.json lists them.
#[derive(Debug, Clone, Serialize)]
struct Window {
    group: Group,
    side: &'static str,
    round: u32,
    start_s: f64,
    seconds: f64,
    /// What it measured, in a few words, or why it failed.
    result: String,
    /// The run directory of a window of the cell's own processes.
    #[serde(skip_serializing_if = "Option::is_none")]
    dir: Option<PathBuf>,
}

/// What a group leaves: its rows, its details for bench.json, its decomposition.
#[derive(Default)]
struct Outcome {
    rows: Vec<Row>,
    details: serde_json::Map<String, serde_json::Value>,
    decompositions: Vec<(&'static str, DecompositionReport)>,
    /// Extra markdown below the table (the sustained rates).
    tables: Vec<String>,
}

/// The bench while it runs.
struct Bench {
    /// The executable of the windows' `nerve run`.
    nerve: PathBuf,
    dir: PathBuf,
    /// The cell every variant extends (absolute).
    cell_path: PathBuf,
    cell: CellConfig,
    /// The doctor's request for the cell at its own rate.
    probe: Request,
    plan: Plan,
    cyclictest: Result<(), String>,
    started: Instant,
    start_unix_s: f64,
    windows: Vec<Window>,
    total_windows: usize,
}

/// Where the cell comes from: the variants extend it by its path.
#[derive(Debug, Clone)]
pub enum CellFile {
    /// A cell file, absolute (the variants name it from the bench's own directory).
    Path(PathBuf),
    /// A cell without a file of its own (the built-in paper cell): its text, written into
    /// the run directory's `cells/` as `file_name` for the variants to extend.
    Text { file_name: String, text: String },
}

/// Everything a bench needs from its caller.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The `nerve` executable whose `nerve run` the windows of the cell's own processes
    /// start.
    pub nerve: PathBuf,
    /// The cell, loaded from [`Setup::cell_file`].
    pub cell: CellConfig,
    pub cell_file: CellFile,
    /// What the cell needs from the machine, as `nerve doctor` asks the probe: the doctor's
    /// thread runs it, at each rate of the sustained-rate figure with that rate.
    pub probe: Request,
    pub plan: Plan,
    /// The run directory (default: `runs/bench-<UTC time>`).
    pub out: Option<PathBuf>,
}

/// Runs the plan's groups and writes the run directory; returns the table (table.md) for
/// the caller to print. Progress, a line per window, goes to stderr as the bench runs.
pub fn run(setup: Setup) -> Result<String, String> {
    let Setup {
        nerve,
        cell,
        cell_file,
        probe,
        plan,
        out,
    } = setup;
    // The cell first, so a bad one leaves no run directory behind.
    let problems = cell.realtime_plant_problems();
    if !problems.is_empty() {
        let path = match &cell_file {
            CellFile::Path(p) => p.clone(),
            CellFile::Text { file_name, .. } => file_name.into(),
        };
        return Err(nerve_config::ConfigError::invalid(&path, problems).to_string());
    }
    let dir = nerve_report::create_run_dir(out.as_deref(), Path::new("runs"), "bench")
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    let dir = std::fs::canonicalize(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let cells = dir.join("cells");
    std::fs::create_dir_all(&cells).map_err(|e| format!("{}: {e}", cells.display()))?;
    // The variants extend the cell by its path: a cell without a file is written beside them.
    let cell_path = match cell_file {
        CellFile::Path(p) => p,
        CellFile::Text { file_name, text } => {
            let p = cells.join(file_name);
            std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
            p
        }
    };
    let cyclictest = baseline::cyclictest_available();
    let mut machine = Machine::now(match &cyclictest {
        Ok(()) => "installed".into(),
        Err(why) => why.clone(),
    });
    let steal_start = report::steal_jiffies();
    let mut bench = Bench {
        total_windows: plan.windows(cyclictest.is_ok()),
        dir,
        nerve,
        cell_path,
        cell,
        probe,
        plan,
        cyclictest,
        started: Instant::now(),
        start_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
        windows: Vec::new(),
    };
    eprintln!(
        "nerve bench: {} ({} Hz), {} s windows x {} rounds, interleaved with the baselines; {} windows, run directory {}",
        bench.cell.name,
        bench.cell.timing.rate_hz,
        bench.plan.seconds,
        bench.plan.rounds,
        bench.total_windows,
        bench.dir.display()
    );
    let mut outcome = Outcome::default();
    for group in bench.plan.groups.clone() {
        let part = match group {
            Group::Cell => bench.cell_group(),
            Group::Spin => bench.roundtrip_group(Waits::Spin),
            Group::Event => bench.roundtrip_group(Waits::Event),
            Group::Lockstep => bench.lockstep_group(),
            Group::Rates => bench.rates_group(),
            Group::Commands => bench.commands_group(),
        }?;
        outcome.rows.extend(part.rows);
        outcome.details.extend(part.details);
        outcome.decompositions.extend(part.decompositions);
        outcome.tables.extend(part.tables);
    }
    machine.load_average_end = report::load_average();
    machine.steal_ms = steal_start
        .zip(report::steal_jiffies())
        .map(|(a, b)| (b.saturating_sub(a)) as f64 * 1e3 / clock_ticks_per_s());
    bench.finish(&machine, &outcome)
}

/// USER_HZ, the unit of /proc/stat.
fn clock_ticks_per_s() -> f64 {
    match nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK) {
        Ok(Some(hz)) if hz > 0 => hz as f64,
        _ => 100.0,
    }
}

impl Bench {
    fn elapsed_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Prints the progress line of the window about to run.
    fn announce(&self, what: &str) {
        eprintln!(
            "nerve bench: [{}/{}] {:6.1} s  {what}",
            self.windows.len() + 1,
            self.total_windows,
            self.elapsed_s()
        );
    }

    fn done(&mut self, window: Window) {
        eprintln!("             -> {}", window.result);
        self.windows.push(window);
    }

    fn namespace(&self) -> String {
        format!("bench-{}-{}", std::process::id(), self.windows.len())
    }

    /// Writes `variant`'s cell and announces its window (`what` after the variant): the
    /// cell's path and the window's run directory.
    fn prepare(
        &self,
        round: u32,
        variant: &Variant,
        what: &str,
    ) -> Result<(PathBuf, PathBuf), String> {
        let path = cell_run::write_variant(
            &self.dir.join("cells"),
            &self.cell_path,
            &self.cell,
            variant,
        )?;
        self.announce(&format!(
            "nerve run {} ({} {} s at {} Hz){what}",
            variant.name, variant.mode, variant.duration_s, variant.rate_hz
        ));
        let dir = self
            .dir
            .join("runs")
            .join(format!("{}-{round}", variant.name));
        Ok((path, dir))
    }

    /// A window of the cell's own processes on `variant`.
    fn nerve_window(
        &mut self,
        group: Group,
        round: u32,
        variant: &Variant,
    ) -> (Result<CellRun, String>, f64) {
        let start_s = self.elapsed_s();
        let (path, dir) = match self.prepare(round, variant, "") {
            Ok(p) => p,
            Err(e) => return (Err(e), start_s),
        };
        let result = cell_run::run(
            &self.nerve,
            &path,
            &dir,
            &self.namespace(),
            variant.duration_s,
        );
        let summary = match &result {
            Ok(r) => {
                let misses = r.ticks.iter().filter(|t| t.missed).count();
                let mut s = if variant.mode == LoopMode::Lockstep {
                    format!(
                        "{} cycles, {} /s",
                        r.state_times_ns.len(),
                        grouped(cycles_per_s(&r.state_times_ns))
                    )
                } else {
                    let roundtrips: Vec<u64> = r
                        .ticks
                        .iter()
                        .filter_map(|t| Some(t.received_ns? - t.published_ns))
                        .collect();
                    let period = (1e9 / variant.rate_hz).round() as u64;
                    let wakeups: Vec<u64> = plant_wakeups(&r.ticks, period).collect();
                    format!(
                        "{} ticks, {misses} misses, round trip p50 {}, plant wake-up p99 {}",
                        r.ticks.len(),
                        us(median(&roundtrips)),
                        us(quantile(&wakeups, 0.99))
                    )
                };
                if let Some(p) = &r.plant {
                    s.push_str(&format!(", {} overruns", p.overruns));
                }
                if let Some(problem) = &r.problem {
                    s.push_str(&format!(" ({problem})"));
                }
                s
            }
            Err(e) => format!("failed: {e}"),
        };
        // A lockstep run's duration is simulated time (100 s for 100 000 cycles at 1 kHz);
        // its window is the wall time it took, as on the raw side.
        let seconds = match variant.mode {
            LoopMode::Lockstep => self.elapsed_s() - start_s,
            LoopMode::Realtime => variant.duration_s,
        };
        self.done(Window {
            group,
            side: "nerve",
            round,
            start_s,
            seconds,
            result: summary,
            dir: Some(dir),
        });
        (result, start_s)
    }

    /// A whole `nerve run` of `variant`, timed as a user waits for it: start-up, the loop
    /// and the outputs after it. Its window is the process's wall time.
    fn whole_window(
        &mut self,
        round: u32,
        side: &'static str,
        variant: &Variant,
    ) -> Result<WholeRun, String> {
        let start_s = self.elapsed_s();
        let (path, dir) = self.prepare(round, variant, ", the whole process")?;
        let result = cell_run::whole_run(
            &self.nerve,
            &path,
            &dir,
            &self.namespace(),
            variant.duration_s,
        );
        let (summary, seconds) = match &result {
            Ok(r) => (
                format!(
                    "{} cycles, the whole process {:.3} s{}",
                    r.cycles,
                    r.wall_s,
                    r.problem
                        .as_ref()
                        .map(|p| format!(" ({p})"))
                        .unwrap_or_default()
                ),
                r.wall_s,
            ),
            Err(e) => (format!("failed: {e}"), self.elapsed_s() - start_s),
        };
        self.done(Window {
            group: Group::Lockstep,
            side,
            round,
            start_s,
            seconds,
            result: summary,
            dir: Some(dir),
        });
        result
    }

    /// The doctor's thread for the cell at `rate_hz`.
    fn probe_window(
        &mut self,
        group: Group,
        round: u32,
        rate_hz: f64,
        seconds: f64,
    ) -> (Result<baseline::ProbeWindow, String>, f64) {
        let request = Request {
            rate_hz,
            ..self.probe.clone()
        };
        self.announce(&format!(
            "the doctor's wake-up thread ({seconds} s at {rate_hz} Hz)"
        ));
        let start_s = self.elapsed_s();
        let result = baseline::probe(&request, seconds);
        let summary = match &result {
            Ok(w) => format!(
                "{} wake-ups, {} later than {}, {} late ticks, wake-up p99 {}; {}",
                w.measurement.wakeups,
                w.measurement.late_wakeups,
                us(w.measurement.budget_ns),
                w.measurement.late_ticks,
                us(w.measurement.p99_ns),
                w.measurement.scheduling
            ),
            Err(e) => format!("failed: {e}"),
        };
        self.done(Window {
            group,
            side: "probe",
            round,
            start_s,
            seconds,
            result: summary,
            dir: None,
        });
        (result, start_s)
    }

    fn period_ns(&self) -> u64 {
        (1e9 / self.cell.timing.rate_hz).round() as u64
    }

    fn budget_ns(&self) -> u64 {
        (self.cell.plant.deadline_fraction * self.period_ns() as f64) as u64
    }

    fn series(&self, figure: &str, name: &'static str, legend: &str) -> Result<Series, String> {
        Series::create(&self.dir.join(figure), name, legend, self.start_unix_s)
    }

    /// Writes bench.json and table.md; returns the table.
    fn finish(&self, machine: &Machine, o: &Outcome) -> Result<String, String> {
        let wall_s = self.elapsed_s();
        let mut text = format!(
            "nerve bench: {} at {} Hz, {} s windows x {} rounds interleaved with their baselines, {:.0} s in all\n\
             machine: {}\n\n",
            self.cell.name,
            self.cell.timing.rate_hz,
            self.plan.seconds,
            self.plan.rounds,
            wall_s,
            machine.one_line()
        );
        text.push_str(&report::table(&o.rows));
        for r in &o.rows {
            for n in &r.notes {
                text.push_str(&format!("\n- {}: {n}", r.id));
            }
        }
        text.push('\n');
        for t in &o.tables {
            text.push('\n');
            text.push_str(t);
        }
        for (name, d) in &o.decompositions {
            text.push_str(&decomposition_text(name, d));
        }
        text.push_str(&format!("\nrun directory {}\n", self.dir.display()));
        let table_path = self.dir.join("table.md");
        std::fs::write(&table_path, &text).map_err(|e| format!("{}: {e}", table_path.display()))?;
        let value = json!({
            "cell": self.cell.name,
            "cell_file": self.cell_path,
            "rate_hz": self.cell.timing.rate_hz,
            "plan": self.plan,
            "machine": machine,
            "wall_s": wall_s,
            "rows": o.rows,
            "details": o.details,
            "decomposition": o.decompositions.iter().map(|(n, d)| (n.to_string(), json!(d))).collect::<serde_json::Map<_, _>>(),
            "windows": self.windows,
        });
        nerve_report::write_json(&self.dir, "bench.json", &value)?;
        Ok(text)
    }
}

fn note_plot(problems: &mut Vec<String>, result: Result<PathBuf, String>) {
    if let Err(e) = result {
        problems.push(format!("no plot: {e}"));
    }
}

fn per_10k(n: u64, of: u64) -> f64 {
    if of == 0 {
        0.0
    } else {
        n as f64 * 1e4 / of as f64
    }
}

fn ratio_or_zero(n: u64, of: u64) -> f64 {
    if of == 0 { 0.0 } else { n as f64 / of as f64 }
}

/// The median of some values (0 for none).
fn median(values: &[u64]) -> u64 {
    quantile(values, 0.5)
}

/// The value at quantile `q` (the upper rank, as the probe takes it; 0 for none).
fn quantile(values: &[u64], q: f64) -> u64 {
    let mut v = values.to_vec();
    v.sort_unstable();
    let rank = (q * v.len() as f64).ceil() as usize;
    v.get(rank.clamp(1, v.len().max(1)) - 1)
        .copied()
        .unwrap_or(0)
}

fn cycles_per_s(times: &[u64]) -> f64 {
    match (times.first(), times.last()) {
        (Some(a), Some(b)) if b > a => (times.len() - 1) as f64 * 1e9 / (b - a) as f64,
        _ => 0.0,
    }
}

/// The plant's wake-up latencies, counted as the probe counts them: a tick right after one
/// that woke a period or more late was already due, backlog rather than a wake-up.
fn plant_wakeups(ticks: &[cell_run::Tick], period_ns: u64) -> impl Iterator<Item = u64> + '_ {
    let latency = |t: &cell_run::Tick| t.wake_ns.saturating_sub(t.scheduled_ns);
    (0..ticks.len())
        .filter(move |&k| {
            k == 0 || ticks[k - 1].seq + 1 != ticks[k].seq || latency(&ticks[k - 1]) < period_ns
        })
        .map(move |k| latency(&ticks[k]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_fills_in_the_defaults_and_checks_the_ranges() {
        let full = Plan::new(&Options::default()).unwrap();
        assert_eq!(
            (
                full.seconds,
                full.rounds,
                full.rate_seconds,
                full.lockstep_cycles
            ),
            (5.0, 3, 10.0, 100_000)
        );
        assert_eq!(full.groups, Group::ALL);
        let quick = Plan::new(&Options {
            quick: true,
            rounds: Some(2),
            // Asked for out of order: the groups run in their own.
            only: vec![Group::Rates, Group::Cell],
            ..Options::default()
        })
        .unwrap();
        assert_eq!((quick.seconds, quick.rounds), (1.0, 2));
        assert_eq!(quick.groups, [Group::Cell, Group::Rates]);
        assert_eq!(full.process_seconds, [6.0, 60.0]);
        assert_eq!(quick.process_seconds, [1.0, 5.0]);
        for (options, says) in [
            (
                Options {
                    process_seconds: vec![60.0, 6.0],
                    ..Options::default()
                },
                "--process-seconds must be two lengths, the shorter first, each 0.1 to 3600 \
                 seconds, got [60.0, 6.0]",
            ),
            (
                Options {
                    process_seconds: vec![6.0],
                    ..Options::default()
                },
                "--process-seconds must be two lengths, the shorter first, each 0.1 to 3600 \
                 seconds, got [6.0]",
            ),
            (
                Options {
                    rate_seconds: Some(601.0),
                    ..Options::default()
                },
                "--rate-seconds must be 0.1 to 600 seconds, got 601",
            ),
            (
                Options {
                    rounds: Some(101),
                    ..Options::default()
                },
                "--rounds must be 1 to 100, got 101",
            ),
        ] {
            assert_eq!(Plan::new(&options).unwrap_err(), says);
        }
    }

    #[test]
    fn windows_are_counted_per_group() {
        let plan = Plan::new(&Options::default()).unwrap();
        // cell 3 x 4 (3 x 3 without cyclictest), spin 3 x 2, event 3 x 3, lockstep 3 x 4,
        // rates 4 x 2, commands 3 x 2.
        assert_eq!(plan.windows(true), 12 + 6 + 9 + 12 + 8 + 6);
        assert_eq!(plan.windows(false), 9 + 6 + 9 + 12 + 8 + 6);
    }
}
