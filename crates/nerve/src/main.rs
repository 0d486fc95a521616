//! `nerve`: the command line over the nerve libraries. Each subcommand parses its arguments,
//! loads the cell config and hands over to a library; nothing here computes anything.

mod report_table;
mod sim;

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
    /// Run several cells offline and print their metrics as one markdown table.
    Compare {
        /// Cell configs (TOML).
        #[arg(required = true)]
        cells: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim {
            cell,
            out,
            no_plots,
        } => sim::run(&cell, out.as_deref(), !no_plots),
        Command::Compare { cells } => sim::compare(&cells),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
