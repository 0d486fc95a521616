//! `nerve`: the command line over the nerve libraries. Each subcommand parses its arguments,
//! loads the cell config and hands over to a library; nothing here computes anything.

mod adapters;
mod bench;
mod clients;
mod common;
mod controller;
mod doctor;
mod drive_sim;
mod log;
mod outputs;
mod plant;
mod progress;
mod report_table;
mod run;
mod sim;
mod supervisor;
mod sweep;
mod units;

#[global_allocator]
static ALLOCATOR: common::CountingAllocator = common::CountingAllocator;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "nerve",
    version,
    about = "Real-time adaptive RBF control for robot manipulators"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a cell offline in one process (no IPC) and write its run directory.
    Sim {
        /// The cell config (TOML).
        cell: PathBuf,
        /// Run directory (default: <output.dir>/<cell>-<UTC time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Skip the PNG plots (faster, for scripted sweeps).
        #[arg(long)]
        no_plots: bool,
    },
    /// Run a cell as three processes (supervisor, controller, plant) over shared memory, and
    /// the drive simulator when the cell has one.
    Run {
        #[command(flatten)]
        cell: common::CellArgs,
        /// Run directory (default: <output.dir>/<cell>-<UTC time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Skip the one-second wake-up measurement behind the start-up check (the
        /// read-only checks of `nerve doctor` still run).
        #[arg(long)]
        no_check: bool,
    },
    /// The plant process: the clock master and the hardware adapter (simulator or drives).
    Plant {
        #[command(flatten)]
        cell: common::CellArgs,
        /// Where to write plant-status.json.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Simulated CiA 402 drives on a cell's bus, moving the arm one period per SYNC.
    DriveSim {
        #[command(flatten)]
        cell: common::CellArgs,
        /// Where to write drive-sim-status.json.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The controller process.
    Controller {
        #[command(flatten)]
        cell: common::CellArgs,
        /// Where to write controller-status.json.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The supervisor process: bounds, verdicts, histograms, recording, summary.
    Supervisor {
        #[command(flatten)]
        cell: common::CellArgs,
        /// Run directory (default: <output.dir>/<cell>-<UTC time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run several cells offline and print their metrics as one markdown table.
    Compare {
        /// Cell configs (TOML).
        #[arg(required = true)]
        cells: Vec<PathBuf>,
    },
    /// Run a grid of variants of a cell offline, in parallel, and tabulate their metrics.
    Sweep {
        /// The cell config (TOML) the variants start from.
        cell: PathBuf,
        /// KEY=V1,V2,...: a config key (dotted, e.g. controller.k) and its values; repeat for
        /// a grid (every combination runs).
        #[arg(long = "set", value_name = "KEY=VALUES", required = true)]
        sets: Vec<String>,
        /// The metric the rows are sorted by (ascending) and the heat map shows.
        #[arg(long, value_enum, default_value = "rms-second-half")]
        sort: sweep::SortMetric,
        /// Directory for sweep.csv and heatmap.png (default: <output.dir>/<cell>-sweep-<UTC time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Parallel runs (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Can this machine run the cell? Read-only checks and a wake-up measurement; exit 0
    /// when it can run as configured, 3 when it cannot.
    Doctor {
        /// The cell config (TOML); default: the paper cell (configs/paper-two-link.toml).
        cell: Option<PathBuf>,
        /// Print one JSON object instead of lines.
        #[arg(long)]
        json: bool,
        /// Length of the measurement.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// Write systemd units for the cell: one service per process and a target.
    Units(units::UnitsArgs),
    /// Benchmark the real-time loop, every figure beside a baseline measured in the same
    /// run: a table, bench.json, HdrHistogram logs and plots in a run directory.
    Bench(bench::BenchArgs),
    /// Move a running cell's arm to a target (claims control, waits until done, releases).
    Move(clients::MoveArgs),
    /// Bring a running cell's arm to rest and hold it there.
    Hold(clients::HoldArgs),
    /// Watch a running cell: its state, reference and command, as a refreshing line.
    Watch(clients::WatchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The process subcommands prefix what they print with their name, errors included.
    let role = match &cli.command {
        Command::Plant { .. } => Some("plant"),
        Command::Controller { .. } => Some("controller"),
        Command::DriveSim { .. } => Some("drive-sim"),
        Command::Supervisor { .. } => Some("supervisor"),
        _ => None,
    };
    let result = match cli.command {
        Command::Sim {
            cell,
            out,
            no_plots,
        } => sim::run(&cell, out.as_deref(), !no_plots),
        Command::Compare { cells } => sim::compare(&cells),
        Command::Sweep {
            cell,
            sets,
            sort,
            out,
            jobs,
        } => sweep::run(sweep::SweepArgs {
            cell: &cell,
            sets: &sets,
            sort,
            out: out.as_deref(),
            jobs,
        }),
        Command::Doctor {
            cell,
            json,
            seconds,
        } => doctor::run(cell.as_deref(), json, seconds).map_err(Into::into),
        Command::Units(args) => units::run(&args).map_err(Into::into),
        Command::Bench(args) => bench::run(&args).map_err(Into::into),
        Command::Move(args) => Ok(clients::run_move(&args)),
        Command::Hold(args) => Ok(clients::run_hold(&args)),
        Command::Watch(args) => Ok(clients::run_watch(&args)),
        Command::Run {
            cell,
            out,
            no_check,
        } => run::run(&cell, out.as_deref(), no_check).map_err(Into::into),
        Command::Plant { cell, out } => plant::run(&cell, out.as_ref()).map_err(Into::into),
        Command::DriveSim { cell, out } => {
            drive_sim::run(&cell, out.as_deref()).map_err(Into::into)
        }
        Command::Controller { cell, out } => {
            controller::run(&cell, out.as_deref()).map_err(Into::into)
        }
        Command::Supervisor { cell, out } => {
            supervisor::run(&cell, out.as_deref()).map_err(Into::into)
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            match role {
                Some(role) => log::line(role, format_args!("error: {e}")),
                None => eprintln!("error: {e}"),
            }
            ExitCode::from(1)
        }
    }
}
