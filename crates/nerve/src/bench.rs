//! `nerve bench [CELL.toml]`: the real-time loop's latency, every figure beside a baseline
//! measured in the same run. Wiring only: the options, the cell, the doctor's request for
//! it and this executable's path, handed to nerve-bench, which runs the windows and writes
//! the run directory; the table it returns is printed here.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use nerve_bench::{CellFile, Group, Options, Plan, Setup};
use nerve_config::CellConfig;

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
    /// Simulated lengths of the two whole `nerve run --mode lockstep` processes the lockstep
    /// group times, seconds [default: 6,60; --quick: 1,5].
    #[arg(long, value_delimiter = ',', value_name = "SHORT,LONG")]
    pub process_seconds: Vec<f64>,
    /// A short smoke run: every figure, one 1 s window each (5000 lockstep cycles).
    #[arg(long)]
    pub quick: bool,
    /// Only these groups of figures (comma-separated).
    #[arg(long, value_delimiter = ',', value_parser = groups())]
    pub only: Vec<Group>,
    /// Run directory (default: runs/bench-<UTC time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `--only`'s values: the library's groups, by name, each with what it measures.
fn groups() -> impl TypedValueParser<Value = Group> {
    PossibleValuesParser::new(Group::ALL.map(|g| PossibleValue::new(g.name()).help(g.about()))).map(
        |name| {
            Group::ALL
                .into_iter()
                .find(|g| g.name() == name)
                .expect("clap accepts only the groups' names")
        },
    )
}

/// The built-in cell: the paper's.
const PAPER_CELL: &str = include_str!("../../../configs/paper-two-link.toml");

pub fn run(args: &BenchArgs) -> Result<ExitCode, String> {
    let plan = Plan::new(&Options {
        seconds: args.seconds,
        rounds: args.rounds,
        rate_seconds: args.rate_seconds,
        lockstep_cycles: args.lockstep_cycles,
        process_seconds: args.process_seconds.clone(),
        quick: args.quick,
        only: args.only.clone(),
    })?;
    let (cell, cell_file) = match &args.cell {
        Some(p) => {
            let path = std::fs::canonicalize(p).map_err(|e| format!("{}: {e}", p.display()))?;
            (
                CellConfig::load(&path).map_err(|e| e.to_string())?,
                CellFile::Path(path),
            )
        }
        None => (
            CellConfig::parse(PAPER_CELL, "paper-two-link").map_err(|problems| {
                format!("the built-in paper cell does not parse: {problems:?}")
            })?,
            CellFile::Text {
                file_name: "paper-two-link.toml".into(),
                text: PAPER_CELL.into(),
            },
        ),
    };
    let nerve =
        std::env::current_exe().map_err(|e| format!("cannot find the nerve executable: {e}"))?;
    let table = nerve_bench::run(Setup {
        nerve,
        probe: crate::doctor::request(&cell),
        cell,
        cell_file,
        plan,
        out: args.out.clone(),
    })?;
    print!("{table}");
    Ok(ExitCode::SUCCESS)
}
