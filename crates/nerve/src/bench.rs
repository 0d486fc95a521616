//! `nerve bench [CELL.toml]`: the real-time loop's latency, every figure beside a baseline
//! measured in the same run.
//!
//! Each figure alternates short windows of the cell's own processes (`nerve run` on a
//! variant of the cell written into the bench's directory, read back from its recording)
//! with windows of its baseline (the doctor's wake-up thread, cyclictest, a raw iceoryx2
//! ping-pong with nerve's samples), so both see the machine in the same minutes; the order
//! flips every round. Figures, in groups (`--only`):
//!
//! - `cell`, the cell as configured: the plant's wake-up latency against the doctor's
//!   thread and cyclictest (p99); its deadline misses per 10 000 cycles against the
//!   baselines' wake-ups later than the deadline budget;
//! - `spin` and `event`: the state -> torque round trip minus the controller's compute,
//!   with spin waits (configs/bench-spin.toml's) and with event waits, against the raw
//!   ping-pong waiting the same way (p50);
//! - `lockstep`: cycles per second against a raw lockstep ping-pong of the same four
//!   messages (state to the controller and the supervisor, torque, verdict);
//! - `rates`: the highest of 1, 2, 5 and 10 kHz the cell holds without a miss for
//!   `--rate-seconds`, and the highest the doctor's thread wakes within the budget.
//!
//! The realtime groups also decompose the cycle from the samples' timestamps
//! ([`decompose`]) and attribute every miss. Into the run directory: `bench.json`,
//! `table.md`, per figure a directory with one HdrHistogram interval log per side (one
//! interval per window) and `latency.png`, the variants' cells under `cells/` and their run
//! directories under `runs/`.

mod baseline;
mod cell_run;
mod decompose;
mod report;
mod series;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Args, ValueEnum};
use nerve_config::{CellConfig, LoopMode};
use nerve_rt::RtRequest;
use serde::Serialize;
use serde_json::json;

use baseline::{PingPongSetup, PingPongWaits};
use cell_run::{CellRun, Variant, Waits};
use decompose::{Decomposition, DecompositionReport};
use nerve_ipc::pingpong::EventWait;
use report::{Machine, Ratio, Row, Verdict, grouped, percentiles, ratio, us, within};
use series::{Series, plot};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// The cell (default: the paper cell, configs/paper-two-link.toml, built in).
    pub cell: Option<PathBuf>,
    /// Length of each window, seconds [default: 5; --quick: 1].
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Windows per side of each figure, interleaved [default: 3; --quick: 1].
    #[arg(long)]
    pub rounds: Option<u32>,
    /// Length of each window of the sustained-rate figure, seconds [default: 10; --quick: 1].
    #[arg(long)]
    pub rate_seconds: Option<f64>,
    /// Cycles of each lockstep window [default: 100000; --quick: 5000].
    #[arg(long)]
    pub lockstep_cycles: Option<u64>,
    /// A short smoke run: every figure, one 1 s window each (5000 lockstep cycles).
    #[arg(long)]
    pub quick: bool,
    /// Only these groups of figures (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub only: Vec<Group>,
    /// Run directory (default: runs/bench-<UTC time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The groups of figures, each its own windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Wake-up latency and deadline misses of the cell as configured.
    Cell,
    /// Round trip with spin waits.
    Spin,
    /// Round trip with event waits.
    Event,
    /// Lockstep cycles per second.
    Lockstep,
    /// Highest sustained rate.
    Rates,
}

const ALL_GROUPS: [Group; 5] = [
    Group::Cell,
    Group::Spin,
    Group::Event,
    Group::Lockstep,
    Group::Rates,
];

/// The rates of the sustained-rate figure, and the names of their series.
const RATES_HZ: [f64; 4] = [1000.0, 2000.0, 5000.0, 10000.0];
const RATE_NERVE: [&str; 4] = ["nerve_1khz", "nerve_2khz", "nerve_5khz", "nerve_10khz"];
const RATE_PROBE: [&str; 4] = ["probe_1khz", "probe_2khz", "probe_5khz", "probe_10khz"];

/// The longest window accepted (a window's samples are kept in memory).
const MAX_WINDOW_S: f64 = 600.0;

/// What the options come to.
#[derive(Debug, Clone, Serialize)]
struct Plan {
    seconds: f64,
    rounds: u32,
    rate_seconds: f64,
    lockstep_cycles: u64,
    groups: Vec<Group>,
}

impl Plan {
    fn from_args(a: &BenchArgs) -> Result<Self, String> {
        let (seconds, rounds, rate_seconds, cycles) = if a.quick {
            (1.0, 1, 1.0, 5_000)
        } else {
            (5.0, 3, 10.0, 100_000)
        };
        let plan = Plan {
            seconds: a.seconds.unwrap_or(seconds),
            rounds: a.rounds.unwrap_or(rounds),
            rate_seconds: a.rate_seconds.unwrap_or(rate_seconds),
            lockstep_cycles: a.lockstep_cycles.unwrap_or(cycles),
            groups: if a.only.is_empty() {
                ALL_GROUPS.to_vec()
            } else {
                ALL_GROUPS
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
                Group::Spin | Group::Lockstep => r * 2,
                Group::Event => r * 3,
                Group::Rates => RATES_HZ.len() * 2,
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
    dir: PathBuf,
    /// The cell every variant extends (absolute).
    cell_path: PathBuf,
    cell: CellConfig,
    plan: Plan,
    cyclictest: Result<(), String>,
    started: Instant,
    start_unix_s: f64,
    windows: Vec<Window>,
    total_windows: usize,
}

/// The built-in cell: the paper's.
const PAPER_CELL: &str = include_str!("../../../configs/paper-two-link.toml");

pub fn run(args: &BenchArgs) -> Result<ExitCode, String> {
    let plan = Plan::from_args(args)?;
    // The cell first, so a bad one leaves no run directory behind.
    let (cell, given) = match &args.cell {
        Some(p) => {
            let path = std::fs::canonicalize(p).map_err(|e| format!("{}: {e}", p.display()))?;
            (
                CellConfig::load(&path).map_err(|e| e.to_string())?,
                Some(path),
            )
        }
        None => (
            CellConfig::parse(PAPER_CELL, "paper-two-link").map_err(|problems| {
                format!("the built-in paper cell does not parse: {problems:?}")
            })?,
            None,
        ),
    };
    let problems = cell.realtime_plant_problems();
    if !problems.is_empty() {
        let path = given
            .clone()
            .unwrap_or_else(|| "paper-two-link.toml".into());
        return Err(nerve_config::ConfigError::invalid(&path, problems).to_string());
    }
    let dir = nerve_report::create_run_dir(args.out.as_deref(), Path::new("runs"), "bench")
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    let dir = std::fs::canonicalize(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let cells = dir.join("cells");
    std::fs::create_dir_all(&cells).map_err(|e| format!("{}: {e}", cells.display()))?;
    // The variants extend the cell by its path: the built-in one is written beside them.
    let cell_path = match given {
        Some(p) => p,
        None => {
            let p = cells.join("paper-two-link.toml");
            std::fs::write(&p, PAPER_CELL).map_err(|e| format!("{}: {e}", p.display()))?;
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
        cell_path,
        cell,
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

    /// A window of the cell's own processes on `variant`.
    fn nerve_window(
        &mut self,
        group: Group,
        round: u32,
        variant: &Variant,
    ) -> (Result<CellRun, String>, f64) {
        let start_s = self.elapsed_s();
        let path = match cell_run::write_variant(
            &self.dir.join("cells"),
            &self.cell_path,
            &self.cell,
            variant,
        ) {
            Ok(p) => p,
            Err(e) => return (Err(e), start_s),
        };
        let label = format!("{}-{round}", variant.name);
        self.announce(&format!(
            "nerve run {} ({} {} s at {} Hz)",
            variant.name, variant.mode, variant.duration_s, variant.rate_hz
        ));
        let dir = self.dir.join("runs").join(&label);
        let result = cell_run::run(&path, &dir, &self.namespace(), variant.duration_s);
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
        self.done(Window {
            group,
            side: "nerve",
            round,
            start_s,
            seconds: variant.duration_s,
            result: summary,
            dir: Some(dir),
        });
        (result, start_s)
    }

    /// The doctor's thread for the cell at `rate_hz`.
    fn probe_window(
        &mut self,
        group: Group,
        round: u32,
        rate_hz: f64,
        seconds: f64,
    ) -> (Result<baseline::ProbeWindow, String>, f64) {
        let mut cell = self.cell.clone();
        cell.timing.rate_hz = rate_hz;
        let request = crate::doctor::request(&cell);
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

    /// The cell as configured: wake-up latency and deadline misses, beside the doctor's
    /// thread and cyclictest.
    fn cell_group(&mut self) -> Result<Outcome, String> {
        let (rate, seconds) = (self.cell.timing.rate_hz, self.plan.seconds);
        let (period, budget) = (self.period_ns(), self.budget_ns());
        let mut wake = [
            self.series("wake_latency", "nerve", "nerve plant")?,
            self.series("wake_latency", "probe", "doctor's thread")?,
            self.series("wake_latency", "cyclictest", "cyclictest")?,
        ];
        let mut lateness = [
            self.series(
                "deadline_misses",
                "nerve",
                "nerve: the controller's answer, after the tick was due",
            )?,
            self.series(
                "deadline_misses",
                "probe",
                "doctor's thread: the wake-up, backlog included",
            )?,
        ];
        let mut decomposition =
            Decomposition::create(&self.dir.join("decomposition"), self.start_unix_s)?;
        let mut nerve = MissCount::default();
        // The same cell with its plant and controller on one CPU (event waits): where the
        // exchange never crosses CPUs, beside the same baselines.
        let mut one_cpu_lateness = self.series(
            "deadline_misses",
            "nerve_one_cpu",
            "nerve, plant and controller on one CPU: the controller's answer",
        )?;
        let mut one_cpu_decomposition =
            Decomposition::create(&self.dir.join("decomposition_one_cpu"), self.start_unix_s)?;
        let mut one_cpu = MissCount::default();
        let mut probe = ProbeCount::default();
        let (mut cyclic_wakeups, mut cyclic_late) = (0u64, 0u64);
        let mut cyclic_failure: Option<String> = None;
        let mut problems = Vec::new();
        for round in 0..self.plan.rounds {
            let mut order = ["nerve", "one_cpu", "probe", "cyclictest"];
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                match side {
                    "one_cpu" => {
                        let variant = Variant {
                            name: "one-cpu".into(),
                            mode: LoopMode::Realtime,
                            rate_hz: rate,
                            duration_s: seconds,
                            waits: Waits::OneCpu,
                        };
                        let (run, start_s) = self.nerve_window(Group::Cell, round, &variant);
                        match run {
                            Ok(run) => {
                                for l in cell_run::service_latencies(&run.ticks)
                                    .into_iter()
                                    .flatten()
                                {
                                    one_cpu_lateness.record(l);
                                }
                                one_cpu.add(&run);
                                one_cpu_decomposition.add(&run.ticks, budget, start_s, seconds);
                                problems.extend(run.problem);
                            }
                            Err(e) => problems.push(e),
                        }
                        one_cpu_lateness.end_window(start_s, seconds)?;
                    }
                    "nerve" => {
                        let variant = Variant {
                            name: "cell".into(),
                            mode: LoopMode::Realtime,
                            rate_hz: rate,
                            duration_s: seconds,
                            waits: Waits::AsConfigured,
                        };
                        let (run, start_s) = self.nerve_window(Group::Cell, round, &variant);
                        match run {
                            Ok(run) => {
                                for l in plant_wakeups(&run.ticks, period) {
                                    wake[0].record(l);
                                }
                                for l in cell_run::service_latencies(&run.ticks)
                                    .into_iter()
                                    .flatten()
                                {
                                    lateness[0].record(l);
                                }
                                nerve.add(&run);
                                decomposition.add(&run.ticks, budget, start_s, seconds);
                                problems.extend(run.problem);
                            }
                            Err(e) => problems.push(e),
                        }
                        wake[0].end_window(start_s, seconds)?;
                        lateness[0].end_window(start_s, seconds)?;
                    }
                    "probe" => {
                        let (w, start_s) = self.probe_window(Group::Cell, round, rate, seconds);
                        match w {
                            Ok(w) => {
                                for l in w.wakeups() {
                                    wake[1].record(l);
                                }
                                for &l in &w.latencies {
                                    lateness[1].record(l);
                                }
                                probe.add(&w.measurement);
                            }
                            Err(e) => problems.push(format!("probe: {e}")),
                        }
                        wake[1].end_window(start_s, seconds)?;
                        lateness[1].end_window(start_s, seconds)?;
                    }
                    _ => {
                        if self.cyclictest.is_err() {
                            continue;
                        }
                        let plant = &self.cell.timing.plant;
                        self.announce(&format!("cyclictest ({seconds} s at {rate} Hz)"));
                        let start_s = self.elapsed_s();
                        let out = self
                            .dir
                            .join("wake_latency")
                            .join(format!("cyclictest-{round}.txt"));
                        let result =
                            baseline::cyclictest(plant.priority, plant.cpu, period, seconds, &out);
                        let summary = match &result {
                            Ok(w) => {
                                for &(bin, count) in &w.bins {
                                    for _ in 0..count {
                                        wake[2].record(bin * 1000 + 500);
                                    }
                                }
                                for _ in 0..w.overflows {
                                    wake[2].record(w.max_us * 1000);
                                }
                                cyclic_wakeups += w.wakeups();
                                cyclic_late += w.late(budget);
                                format!(
                                    "{} wake-ups, {} later than {}, max {} us",
                                    w.wakeups(),
                                    w.late(budget),
                                    us(budget),
                                    w.max_us
                                )
                            }
                            Err(e) => {
                                problems.push(e.clone());
                                cyclic_failure = Some(e.clone());
                                format!("failed: {e}")
                            }
                        };
                        wake[2].end_window(start_s, seconds)?;
                        self.done(Window {
                            group: Group::Cell,
                            side: "cyclictest",
                            round,
                            start_s,
                            seconds,
                            result: summary,
                            dir: None,
                        });
                    }
                }
            }
        }
        let title = format!("{}: wake-up latency at {rate} Hz", self.cell.name);
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("wake_latency"),
                &title,
                &wake.iter().collect::<Vec<_>>(),
            ),
        );
        let title = format!(
            "{}: how late each tick was served (budget {})",
            self.cell.name,
            us(budget)
        );
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("deadline_misses"),
                &title,
                &[&lateness[0], &one_cpu_lateness, &lateness[1]],
            ),
        );
        let title = format!("{}: the cycle, stage by stage", self.cell.name);
        note_plot(
            &mut problems,
            decomposition.plot(&self.dir.join("decomposition"), &title),
        );
        let title = format!(
            "{}: the cycle, stage by stage, plant and controller on one CPU",
            self.cell.name
        );
        note_plot(
            &mut problems,
            one_cpu_decomposition.plot(&self.dir.join("decomposition_one_cpu"), &title),
        );

        let [nerve_wake, probe_wake, cyclic_wake] = wake.map(|s| s.summary());
        let cyclictest_row = match &self.cyclictest {
            Ok(()) if cyclic_wake.count > 0 => Some(cyclic_wake.clone()),
            _ => None,
        };
        // Wake-up latency, p99.
        let mut ratios = vec![Ratio {
            baseline: "probe".into(),
            ratio: ratio(nerve_wake.p99_ns as f64, probe_wake.p99_ns as f64),
        }];
        let mut baseline = format!("probe {}", us(probe_wake.p99_ns));
        match &cyclictest_row {
            Some(c) => {
                ratios.push(Ratio {
                    baseline: "cyclictest".into(),
                    ratio: ratio(nerve_wake.p99_ns as f64, c.p99_ns as f64),
                });
                baseline.push_str(&format!("; cyclictest {}", us(c.p99_ns)));
            }
            None => baseline.push_str(&format!(
                "; cyclictest: {}",
                self.cyclictest
                    .clone()
                    .err()
                    .or(cyclic_failure.clone())
                    .unwrap_or_else(|| "no wake-ups".into())
            )),
        }
        let counted = nerve_wake.count > 0 && probe_wake.count > 0;
        let wake_row = Row {
            id: "wake_latency_p99",
            figure: format!("plant wake-up latency p99 at {rate} Hz"),
            nerve: us(nerve_wake.p99_ns),
            baseline,
            verdict: if counted {
                within(&ratios, 1.05)
            } else {
                Verdict::NotMeasured
            },
            ratios,
            goal: "p99 within 1.05x".into(),
            notes: problems.clone(),
        };
        // Deadline misses against the wake-ups later than the budget.
        let baselines = MissBaselines {
            probe: &probe,
            cyclictest: cyclictest_row
                .is_some()
                .then_some((cyclic_late, cyclic_wakeups)),
        };
        let d = decomposition.report();
        let cell_row = misses_row(
            "deadline_misses_per_10k",
            format!(
                "deadline misses per 10 000 cycles at {rate} Hz (budget {})",
                us(budget)
            ),
            &nerve,
            &d,
            &baselines,
        );
        let d_one = one_cpu_decomposition.report();
        let one_cpu_row = misses_row(
            "deadline_misses_one_cpu_per_10k",
            "the same, plant and controller on one CPU, event waits".into(),
            &one_cpu,
            &d_one,
            &baselines,
        );
        let mut details = serde_json::Map::new();
        details.insert(
            "cell".into(),
            json!({
                "rate_hz": rate,
                "budget_ns": budget,
                "wake_latency": {"nerve": nerve_wake, "probe": probe_wake, "cyclictest": cyclictest_row},
                "nerve": nerve,
                "nerve_one_cpu": one_cpu,
                "probe": probe,
                "cyclictest": {"wakeups": cyclic_wakeups, "late_wakeups": cyclic_late,
                               "available": self.cyclictest.clone().err().unwrap_or_else(|| "yes".into())},
                "problems": problems,
            }),
        );
        Ok(Outcome {
            rows: vec![wake_row, cell_row, one_cpu_row],
            details,
            decompositions: vec![("cell", d), ("one CPU", d_one)],
            tables: Vec::new(),
        })
    }

    /// The round trip minus the controller's compute, spin or event waits, beside the raw
    /// ping-pong waiting the same way (with events: in iceoryx2's own wait, and in nerve's
    /// ppoll on the listener's descriptor).
    fn roundtrip_group(&mut self, waits: Waits) -> Result<Outcome, String> {
        let (rate, seconds) = (self.cell.timing.rate_hz, self.plan.seconds);
        let budget = self.budget_ns();
        let (name, group, goal) = match waits {
            Waits::Spin => ("spin", Group::Spin, 1.5),
            _ => ("event", Group::Event, 1.2),
        };
        // (file stem, label, waits) of each raw side.
        let raws: &[(&'static str, &'static str, PingPongWaits)] = match waits {
            Waits::Spin => &[("raw", "raw iceoryx2, spin", PingPongWaits::Spin)],
            _ => &[
                (
                    "raw",
                    "raw iceoryx2, timed_wait_all",
                    PingPongWaits::Event(EventWait::Iceoryx2),
                ),
                (
                    "raw_fd_poll",
                    "raw iceoryx2, fd poll",
                    PingPongWaits::Event(EventWait::PollFd),
                ),
            ],
        };
        let figure = format!("roundtrip_{name}");
        let mut nerve_rt = self.series(&figure, "nerve", "nerve")?;
        let mut raw_rt = raws
            .iter()
            .map(|&(file, label, _)| self.series(&figure, file, label))
            .collect::<Result<Vec<_>, _>>()?;
        let mut raw_counts = vec![(0u64, 0u64); raws.len()];
        let mut decomposition = Decomposition::create(
            &self.dir.join(format!("decomposition_{name}")),
            self.start_unix_s,
        )?;
        let mut nerve = MissCount::default();
        let mut problems = Vec::new();
        let t = &self.cell.timing;
        // The raw ends run where the variant's plant and controller run: pinned, the
        // plant's CPU 0 and the controller's CPU 1 (unpinned, this VM's kernel placed the
        // raw threads so that a hop took 40-65 us where a pinned one takes 6-15 us).
        let rt_request = |priority, cpu| RtRequest {
            priority,
            cpu: Some(cpu),
            lock_memory: false,
            dma_latency: t.dma_latency,
        };
        let (plant_rt, controller_rt) = (
            rt_request(t.plant.priority, 0),
            rt_request(t.controller.priority, 1),
        );
        for round in 0..self.plan.rounds {
            // Side 0 is nerve, then the raw ones; every other round backwards.
            let mut order: Vec<usize> = (0..=raws.len()).collect();
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                if side == 0 {
                    let variant = Variant {
                        name: name.into(),
                        mode: LoopMode::Realtime,
                        rate_hz: rate,
                        duration_s: seconds,
                        waits,
                    };
                    let (run, start_s) = self.nerve_window(group, round, &variant);
                    match run {
                        Ok(run) => {
                            for t in &run.ticks {
                                if let (Some(a), Some(r)) = (t.torque, t.received_ns) {
                                    nerve_rt.record(
                                        r.saturating_sub(t.published_ns)
                                            .saturating_sub(a.compute_ns),
                                    );
                                }
                            }
                            nerve.add(&run);
                            decomposition.add(&run.ticks, budget, start_s, seconds);
                            problems.extend(run.problem);
                        }
                        Err(e) => problems.push(e),
                    }
                    nerve_rt.end_window(start_s, seconds)?;
                    continue;
                }
                let (_, label, raw_waits) = raws[side - 1];
                self.announce(&format!(
                    "{label} ping-pong, {name} waits ({seconds} s at {rate} Hz)"
                ));
                let start_s = self.elapsed_s();
                let result = baseline::pingpong(&PingPongSetup {
                    namespace: self.namespace(),
                    waits: raw_waits,
                    period_ns: self.period_ns(),
                    budget_ns: budget,
                    seconds,
                    plant: plant_rt.clone(),
                    controller: controller_rt.clone(),
                });
                let summary = match &result {
                    Ok(w) => {
                        for &v in &w.exchanges.roundtrips_ns {
                            raw_rt[side - 1].record(v);
                        }
                        raw_counts[side - 1].0 += w.exchanges.misses;
                        raw_counts[side - 1].1 += w.exchanges.cycles;
                        let failed: Vec<String> = w
                            .plant_rt
                            .failures()
                            .into_iter()
                            .chain(w.controller_rt.failures())
                            .map(|(what, why)| format!("{what}: {why}"))
                            .collect();
                        if !failed.is_empty() {
                            problems.push(format!("{label} set-up: {}", failed.join("; ")));
                        }
                        format!(
                            "{} cycles, {} misses, round trip minus compute p50 {}",
                            w.exchanges.cycles,
                            w.exchanges.misses,
                            us(median(&w.exchanges.roundtrips_ns))
                        )
                    }
                    Err(e) => {
                        problems.push(e.clone());
                        format!("failed: {e}")
                    }
                };
                raw_rt[side - 1].end_window(start_s, seconds)?;
                self.done(Window {
                    group,
                    side: label,
                    round,
                    start_s,
                    seconds,
                    result: summary,
                    dir: None,
                });
            }
        }
        let all: Vec<&Series> = std::iter::once(&nerve_rt).chain(&raw_rt).collect();
        let title = format!(
            "{}: state -> torque round trip minus compute, {name} waits",
            self.cell.name
        );
        note_plot(&mut problems, plot(&self.dir.join(&figure), &title, &all));
        let title = format!(
            "{}: the cycle, stage by stage, {name} waits",
            self.cell.name
        );
        note_plot(
            &mut problems,
            decomposition.plot(&self.dir.join(format!("decomposition_{name}")), &title),
        );
        let n = nerve_rt.summary();
        let raw: Vec<_> = raw_rt.iter().map(Series::summary).collect();
        let ratios: Vec<Ratio> = raws
            .iter()
            .zip(&raw)
            .map(|((_, label, _), r)| Ratio {
                baseline: (*label).into(),
                ratio: ratio(n.p50_ns as f64, r.p50_ns as f64),
            })
            .collect();
        let mut notes: Vec<String> = raws
            .iter()
            .zip(&raw)
            .zip(&raw_counts)
            .map(|(((_, label, _), r), &(misses, cycles))| {
                format!(
                    "p99: nerve {}, {label} {} ({}); deadline misses per 10 000: nerve {:.1}, {label} {:.1}",
                    us(n.p99_ns),
                    us(r.p99_ns),
                    report::fmt_ratio(ratio(n.p99_ns as f64, r.p99_ns as f64)),
                    per_10k(nerve.misses, nerve.ticks),
                    per_10k(misses, cycles)
                )
            })
            .collect();
        notes.extend(problems.iter().cloned());
        let measured = n.count > 0 && raw.iter().all(|r| r.count > 0);
        let row = Row {
            id: if waits == Waits::Spin {
                "roundtrip_spin_p50"
            } else {
                "roundtrip_event_p50"
            },
            figure: format!("state -> torque round trip minus compute, {name} waits, p50"),
            nerve: us(n.p50_ns),
            baseline: raws
                .iter()
                .zip(&raw)
                .map(|((_, label, _), r)| format!("{label} ping-pong {}", us(r.p50_ns)))
                .collect::<Vec<_>>()
                .join("; "),
            verdict: if measured {
                within(&ratios, goal)
            } else {
                Verdict::NotMeasured
            },
            ratios,
            goal: format!("within {goal}x of two one-way hops"),
            notes,
        };
        let raw_json: serde_json::Map<String, serde_json::Value> = raws
            .iter()
            .zip(&raw)
            .zip(&raw_counts)
            .map(|(((_, label, _), r), &(misses, cycles))| {
                (
                    (*label).to_owned(),
                    json!({"roundtrip": r, "misses": misses, "cycles": cycles}),
                )
            })
            .collect();
        let mut details = serde_json::Map::new();
        details.insert(
            figure.clone(),
            json!({"nerve": n, "nerve_counts": nerve, "raw": raw_json, "problems": problems}),
        );
        Ok(Outcome {
            rows: vec![row],
            details,
            decompositions: vec![(name, decomposition.report())],
            tables: Vec::new(),
        })
    }

    /// Lockstep cycles per second, beside a raw lockstep ping-pong.
    fn lockstep_group(&mut self) -> Result<Outcome, String> {
        let cycles = self.plan.lockstep_cycles;
        let rate = self.cell.timing.rate_hz;
        let mut period = [
            self.series("lockstep", "nerve", "nerve")?,
            self.series("lockstep", "raw", "raw iceoryx2")?,
        ];
        let mut spans = [(0u64, 0u64); 2];
        let mut problems = Vec::new();
        for round in 0..self.plan.rounds {
            let mut order = [0, 1];
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                let (times, start_s) = if side == 0 {
                    let variant = Variant {
                        name: "lockstep".into(),
                        mode: LoopMode::Lockstep,
                        rate_hz: rate,
                        duration_s: cycles as f64 / rate,
                        waits: Waits::AsConfigured,
                    };
                    let (run, start_s) = self.nerve_window(Group::Lockstep, round, &variant);
                    (
                        run.map(|r| {
                            problems.extend(r.problem);
                            r.state_times_ns
                        }),
                        start_s,
                    )
                } else {
                    self.announce(&format!(
                        "raw iceoryx2 lockstep ping-pong ({cycles} cycles)"
                    ));
                    let start_s = self.elapsed_s();
                    let result =
                        baseline::lockstep(&self.namespace(), cycles).map(|w| w.state_times_ns);
                    let summary = match &result {
                        Ok(t) => format!("{} cycles, {} /s", t.len(), grouped(cycles_per_s(t))),
                        Err(e) => format!("failed: {e}"),
                    };
                    self.done(Window {
                        group: Group::Lockstep,
                        side: "raw",
                        round,
                        start_s,
                        seconds: self.elapsed_s() - start_s,
                        result: summary,
                        dir: None,
                    });
                    (result, start_s)
                };
                match times {
                    Ok(t) => {
                        for w in t.windows(2) {
                            period[side].record(w[1].saturating_sub(w[0]));
                        }
                        if let (Some(a), Some(b)) = (t.first(), t.last()) {
                            spans[side].0 += t.len() as u64 - 1;
                            spans[side].1 += b - a;
                        }
                    }
                    Err(e) => problems.push(e),
                }
                period[side].end_window(start_s, self.elapsed_s() - start_s)?;
            }
        }
        let title = format!("{}: lockstep cycle time", self.cell.name);
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("lockstep"),
                &title,
                &period.iter().collect::<Vec<_>>(),
            ),
        );
        let rate_of = |(n, ns): (u64, u64)| {
            if ns > 0 {
                n as f64 * 1e9 / ns as f64
            } else {
                0.0
            }
        };
        let (nerve, raw) = (rate_of(spans[0]), rate_of(spans[1]));
        let r = ratio(nerve, raw);
        let verdict = if nerve == 0.0 || raw == 0.0 {
            Verdict::NotMeasured
        } else if r.is_some_and(|r| r >= 1.0 / 3.0) && nerve >= 100_000.0 {
            Verdict::Met
        } else {
            Verdict::Missed
        };
        let [n, w] = period.map(|s| s.summary());
        let mut notes = vec![format!(
            "cycle time: nerve {}; raw {}",
            percentiles(&n),
            percentiles(&w)
        )];
        notes.extend(problems.iter().cloned());
        let mut details = serde_json::Map::new();
        details.insert(
            "lockstep".into(),
            json!({"nerve_cycles_per_s": nerve, "raw_cycles_per_s": raw,
                   "nerve_cycle": n, "raw_cycle": w, "problems": problems}),
        );
        Ok(Outcome {
            rows: vec![Row {
                id: "lockstep_cycles_per_s",
                figure: "lockstep cycles per second".into(),
                nerve: grouped(nerve),
                baseline: format!("raw 4-message lockstep ping-pong: {}", grouped(raw)),
                ratios: vec![Ratio {
                    baseline: "raw".into(),
                    ratio: r,
                }],
                goal: "at least 1/3 of raw, and at least 100 000".into(),
                verdict,
                notes,
            }],
            details,
            ..Outcome::default()
        })
    }

    /// The highest rate without a miss, the cell's and the doctor's thread's.
    fn rates_group(&mut self) -> Result<Outcome, String> {
        let seconds = self.plan.rate_seconds;
        let mut nerve_series = Vec::new();
        let mut probe_series = Vec::new();
        for i in 0..RATES_HZ.len() {
            let khz = RATES_HZ[i] / 1e3;
            nerve_series.push(self.series("rates", RATE_NERVE[i], &format!("nerve {khz} kHz"))?);
            probe_series.push(self.series(
                "rates",
                RATE_PROBE[i],
                &format!("doctor's thread {khz} kHz"),
            )?);
        }
        let mut rows = Vec::new();
        let mut problems = Vec::new();
        for (i, &rate) in RATES_HZ.iter().enumerate() {
            let mut order = ["nerve", "probe"];
            if i % 2 == 1 {
                order.reverse();
            }
            let mut nerve: Option<MissCount> = None;
            let mut probe: Option<ProbeCount> = None;
            for side in order {
                if side == "nerve" {
                    let variant = Variant {
                        name: format!("rate-{rate}"),
                        mode: LoopMode::Realtime,
                        rate_hz: rate,
                        duration_s: seconds,
                        waits: Waits::AsConfigured,
                    };
                    let (run, start_s) = self.nerve_window(Group::Rates, 0, &variant);
                    match run {
                        Ok(run) => {
                            for l in cell_run::service_latencies(&run.ticks)
                                .into_iter()
                                .flatten()
                            {
                                nerve_series[i].record(l);
                            }
                            let mut c = MissCount::default();
                            c.add(&run);
                            nerve = Some(c);
                            problems.extend(run.problem);
                        }
                        Err(e) => problems.push(e),
                    }
                    nerve_series[i].end_window(start_s, seconds)?;
                } else {
                    let (w, start_s) = self.probe_window(Group::Rates, 0, rate, seconds);
                    match w {
                        Ok(w) => {
                            for &l in &w.latencies {
                                probe_series[i].record(l);
                            }
                            let mut c = ProbeCount::default();
                            c.add(&w.measurement);
                            probe = Some(c);
                        }
                        Err(e) => problems.push(format!("probe: {e}")),
                    }
                    probe_series[i].end_window(start_s, seconds)?;
                }
            }
            rows.push(RateRow {
                rate_hz: rate,
                nerve,
                probe,
            });
        }
        let all: Vec<&Series> = nerve_series.iter().chain(&probe_series).collect();
        let title = format!("{}: how late each tick was served, by rate", self.cell.name);
        note_plot(&mut problems, plot(&self.dir.join("rates"), &title, &all));
        let highest = |ok: &dyn Fn(&RateRow) -> bool| {
            rows.iter()
                .filter(|r| ok(r))
                .map(|r| r.rate_hz)
                .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.max(r))))
        };
        let nerve_best = highest(&|r| {
            r.nerve
                .as_ref()
                .is_some_and(|n| n.ticks > 0 && n.misses == 0 && n.overruns == 0)
        });
        let probe_best = highest(&|r| {
            r.probe
                .as_ref()
                .is_some_and(|p| p.wakeups > 0 && p.late_wakeups == 0)
        });
        let khz = |r: Option<f64>| r.map_or("none".to_owned(), |r| format!("{} kHz", r / 1e3));
        let mut table = format!(
            "Sustained rates, {seconds} s each (nerve: the cell as configured at each rate; probe: the doctor's thread):\n\n\
             | rate | nerve misses | nerve overruns | cycles | probe wake-ups later than the budget | probe late ticks | wake-ups |\n|---|---|---|---|---|---|---|\n"
        );
        for r in &rows {
            let n = r.nerve.as_ref();
            let p = r.probe.as_ref();
            let cell = |v: Option<u64>| v.map_or("-".to_owned(), |v| v.to_string());
            table.push_str(&format!(
                "| {} kHz | {} | {} | {} | {} | {} | {} |\n",
                r.rate_hz / 1e3,
                cell(n.map(|n| n.misses)),
                cell(n.map(|n| n.overruns)),
                cell(n.map(|n| n.ticks)),
                cell(p.map(|p| p.late_wakeups)),
                cell(p.map(|p| p.late_ticks)),
                cell(p.map(|p| p.wakeups)),
            ));
        }
        let mut details = serde_json::Map::new();
        details.insert(
            "rates".into(),
            json!({"seconds": seconds, "rates": rows, "problems": problems}),
        );
        Ok(Outcome {
            rows: vec![Row {
                id: "highest_sustained_rate",
                figure: format!("highest rate of 1, 2, 5, 10 kHz with no miss over {seconds} s"),
                nerve: khz(nerve_best),
                baseline: format!("probe: {}", khz(probe_best)),
                ratios: Vec::new(),
                goal: "report both".into(),
                verdict: Verdict::Reported,
                notes: problems,
            }],
            details,
            tables: vec![table],
            ..Outcome::default()
        })
    }

    /// Writes bench.json and table.md and prints the table.
    fn finish(&self, machine: &Machine, o: &Outcome) -> Result<ExitCode, String> {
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
        crate::common::write_json(&self.dir, "bench.json", &value)?;
        print!("{text}");
        Ok(ExitCode::SUCCESS)
    }
}

/// One stage table and the miss attribution, markdown.
fn decomposition_text(name: &str, d: &DecompositionReport) -> String {
    let mut out = format!(
        "\nThe cycle, stage by stage ({name}):\n\n| stage | p50 | p99 | p99.9 | max | values |\n|---|---|---|---|---|---|\n"
    );
    for stage in decompose::STAGES {
        if let Some(s) = d.stages.get(stage) {
            out.push_str(&format!(
                "| {stage} | {} | {} | {} | {} | {} |\n",
                us(s.p50_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns),
                s.count
            ));
        }
    }
    let m = &d.misses;
    if m.misses > 0 {
        let median_max = |v: &[u64]| {
            let mut v = v.to_vec();
            v.sort_unstable();
            match (v.get(v.len() / 2), v.last()) {
                (Some(&p50), Some(&max)) => format!("p50 {}, at most {}", us(p50), us(max)),
                _ => "-".into(),
            }
        };
        let late: Vec<String> = m
            .late_by_stage
            .iter()
            .map(|(s, n)| format!("{n} at {s}"))
            .collect();
        out.push_str(&format!(
            "\nMisses ({name}): {} in {} ticks. {} never answered (the controller answered a later \
             state first); {} answered late ({}), {} after the deadline, {} of them in ticks the \
             plant too woke for later than the budget. {} stalls (runs of consecutive misses; \
             lengths 1 / 2-3 / 4-9 / 10-99 / 100+: {:?}), the longest {} ticks; the plant too \
             woke later than the budget in {} of them; the controller was away {} per stall.\n",
            m.misses,
            m.ticks,
            m.unanswered,
            m.misses - m.unanswered,
            if late.is_empty() {
                "none".into()
            } else {
                late.join(", ")
            },
            median_max(&m.late_answers_ns),
            m.late_answers_plant_late,
            m.episodes,
            m.episode_lengths,
            m.longest_episode,
            m.episodes_plant_late,
            median_max(&m.controller_gaps_ns),
        ));
    }
    out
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

/// What the cell's deadline misses are set beside: the doctor's thread, and cyclictest's
/// (late wake-ups, wake-ups) when it ran.
struct MissBaselines<'a> {
    probe: &'a ProbeCount,
    cyclictest: Option<(u64, u64)>,
}

/// A deadline-miss row: the cell's misses per 10 000 cycles against the baselines' wake-ups
/// later than the budget per 10 000, and in a note the like-for-like counts (stalls against
/// stalls, misses per stall against late ticks per stall).
fn misses_row(
    id: &'static str,
    figure: String,
    nerve: &MissCount,
    d: &DecompositionReport,
    b: &MissBaselines<'_>,
) -> Row {
    let nerve_rate = per_10k(nerve.misses, nerve.ticks);
    let probe_rate = per_10k(b.probe.late_wakeups, b.probe.wakeups);
    let mut ratios = vec![Ratio {
        baseline: "probe".into(),
        ratio: ratio(nerve_rate, probe_rate),
    }];
    let mut baseline = format!(
        "probe {probe_rate:.1} late wake-ups ({:.0} late ticks with the backlog)",
        per_10k(b.probe.late_ticks, b.probe.ticks)
    );
    if let Some((late, wakeups)) = b.cyclictest {
        let cyclic_rate = per_10k(late, wakeups);
        ratios.push(Ratio {
            baseline: "cyclictest".into(),
            ratio: ratio(nerve_rate, cyclic_rate),
        });
        baseline.push_str(&format!("; cyclictest {cyclic_rate:.1}"));
    }
    Row {
        id,
        figure,
        nerve: format!(
            "{nerve_rate:.1} ({} in {} cycles; {} stalls; {} overruns)",
            nerve.misses, nerve.ticks, d.misses.episodes, nerve.overruns
        ),
        baseline,
        verdict: if nerve.ticks > 0 && b.probe.wakeups > 0 {
            within(&ratios, 2.0)
        } else {
            Verdict::NotMeasured
        },
        ratios,
        goal: "no more than 2x".into(),
        notes: vec![format!(
            "stalls per 10 000 cycles: nerve {:.1} (runs of consecutive misses), probe {:.1} \
             (runs of late ticks); misses per stall: nerve {:.1}, probe late ticks per stall {:.1}; \
             ticks the plant skipped after its own overruns: {} (the probe's late ticks: {})",
            per_10k(d.misses.episodes, nerve.ticks),
            per_10k(b.probe.stalls, b.probe.ticks),
            ratio_or_zero(nerve.misses, d.misses.episodes),
            ratio_or_zero(b.probe.late_ticks, b.probe.stalls),
            nerve.skipped_ticks,
            b.probe.late_ticks
        )],
    }
}

/// The cell's own counts over some windows.
#[derive(Debug, Clone, Default, Serialize)]
struct MissCount {
    ticks: u64,
    misses: u64,
    /// The plant's overruns (it woke more than a period late) and the ticks they skipped.
    overruns: u64,
    skipped_ticks: u64,
    late_torques: u64,
}

impl MissCount {
    fn add(&mut self, run: &CellRun) {
        self.ticks += run.ticks.len() as u64;
        self.misses += run.ticks.iter().filter(|t| t.missed).count() as u64;
        if let Some(p) = &run.plant {
            self.overruns += p.overruns;
            self.skipped_ticks += p.skipped_ticks;
            self.late_torques += p.late_torques;
        }
    }
}

/// The doctor's thread's counts over some windows.
#[derive(Debug, Clone, Default, Serialize)]
struct ProbeCount {
    ticks: u64,
    wakeups: u64,
    late_wakeups: u64,
    late_ticks: u64,
    stalls: u64,
    longest_stall_ticks: u64,
    max_ns: u64,
    scheduling: String,
}

impl ProbeCount {
    fn add(&mut self, m: &nerve_rt::probe::Measurement) {
        self.ticks += m.cycles;
        self.wakeups += m.wakeups;
        self.late_wakeups += m.late_wakeups;
        self.late_ticks += m.late_ticks;
        self.stalls += m.stalls;
        self.longest_stall_ticks = self.longest_stall_ticks.max(m.longest_stall_ticks);
        self.max_ns = self.max_ns.max(m.max_ns);
        self.scheduling = m.scheduling.clone();
    }
}

/// One rate of the sustained-rate figure.
#[derive(Debug, Clone, Serialize)]
struct RateRow {
    rate_hz: f64,
    nerve: Option<MissCount>,
    probe: Option<ProbeCount>,
}
