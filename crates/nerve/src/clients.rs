//! `nerve move`, `nerve hold` and `nerve watch`: nerve-client from the command line.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Args;
use nerve_client::{Client, Error, MoveOptions, Status, Target};
use nerve_config::CellConfig;

/// Which cell, and how to reach it.
#[derive(Args, Debug, Clone)]
pub struct CellTarget {
    /// The cell: its config file (checked against the running cell), or its namespace.
    pub cell: String,
    /// Its namespace, when the config file's is not the one it runs under.
    #[arg(long)]
    pub namespace: Option<String>,
    /// Reach it through its Unix socket (for a user in its `commands.group`).
    #[arg(long)]
    pub socket: Option<PathBuf>,
}

#[derive(Args, Debug, Clone)]
pub struct MoveArgs {
    #[command(flatten)]
    pub target: CellTarget,
    /// A joint-space target, rad (one per joint).
    #[arg(long, num_args = 1.., allow_negative_numbers = true, conflicts_with = "task", required_unless_present = "task")]
    pub joints: Option<Vec<f64>>,
    /// A task-space target, m (the planar end-effector position).
    #[arg(long, num_args = 1.., allow_negative_numbers = true)]
    pub task: Option<Vec<f64>>,
    /// Fraction (0, 1] of the cell's velocity limits.
    #[arg(long, default_value_t = 1.0)]
    pub velocity_scaling: f64,
    /// Fraction (0, 1] of the cell's acceleration (and jerk) limits.
    #[arg(long, default_value_t = 1.0)]
    pub acceleration_scaling: f64,
    /// How long to wait for the motion to be done, s.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
}

#[derive(Args, Debug, Clone)]
pub struct HoldArgs {
    #[command(flatten)]
    pub target: CellTarget,
    /// How long to wait for the arm to stand, s.
    #[arg(long, default_value_t = 10.0)]
    pub timeout: f64,
}

#[derive(Args, Debug, Clone)]
pub struct WatchArgs {
    #[command(flatten)]
    pub target: CellTarget,
    /// Stop after this long, s (default: until the cell is gone or Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
}

fn connect(t: &CellTarget, name: &str, read_only: bool) -> Result<Client, Error> {
    if let Some(path) = &t.socket {
        return Client::connect_socket(path, name);
    }
    let as_file = std::path::Path::new(&t.cell);
    if as_file.is_file() {
        let mut cell = CellConfig::load(as_file).map_err(|e| Error::Transport(e.to_string()))?;
        if let Some(ns) = &t.namespace {
            cell.ipc.namespace = Some(ns.clone());
        }
        if read_only {
            return Client::read_only(&cell.namespace());
        }
        return Client::connect_cell(&cell, name);
    }
    let ns = t.namespace.as_deref().unwrap_or(&t.cell);
    if read_only {
        Client::read_only(ns)
    } else {
        Client::connect(ns, name)
    }
}

fn name() -> String {
    format!("nerve-cli-{}", std::process::id())
}

fn fmt_values(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", parts.join(", "))
}

/// One line about a status.
pub fn line(s: &Status) -> String {
    let phase = s.phase().map_or("?", |p| p.name());
    let progress = if s.progress().is_nan() {
        "-".to_owned()
    } else {
        format!("{:3.0} %", 100.0 * s.progress())
    };
    let holder = s.holder().map_or("nobody".to_owned(), |h| {
        format!("{} (pid {})", h.name, h.pid)
    });
    format!(
        "seq {:>8}  {:<10} command {:>4} {progress}{}  |e| {:.2e}  q {}  ref {}  control: {holder}{}",
        s.seq(),
        phase,
        s.command(),
        if s.done() { " done" } else { "" },
        s.error(),
        fmt_values(s.q()),
        fmt_values(s.reference()),
        if s.safe_stop() {
            "  SAFE STOP"
        } else if s.ending() {
            "  ending"
        } else {
            ""
        }
    )
}

fn failed(what: &str, e: Error) -> ExitCode {
    eprintln!("nerve {what}: {e}");
    ExitCode::from(1)
}

pub fn run_move(a: &MoveArgs) -> ExitCode {
    let mut client = match connect(&a.target, &name(), false) {
        Ok(c) => c,
        Err(e) => return failed("move", e),
    };
    let target = match (&a.joints, &a.task) {
        (Some(j), _) => Target::Joints(j),
        (_, Some(t)) => Target::Task(t),
        _ => unreachable!("clap requires one"),
    };
    let options = MoveOptions {
        velocity_scaling: a.velocity_scaling,
        acceleration_scaling: a.acceleration_scaling,
    };
    let started = Instant::now();
    let result = client.claim(Duration::from_secs(2)).and_then(|()| {
        client
            .move_to(target, options)?
            .wait(Duration::from_secs_f64(a.timeout))
    });
    let code = match result {
        Ok(s) => {
            println!(
                "nerve move: done in {:.3} s: {}",
                started.elapsed().as_secs_f64(),
                line(&s)
            );
            ExitCode::SUCCESS
        }
        Err(e) => failed("move", e),
    };
    let _ = client.release();
    code
}

pub fn run_hold(a: &HoldArgs) -> ExitCode {
    let mut client = match connect(&a.target, &name(), false) {
        Ok(c) => c,
        Err(e) => return failed("hold", e),
    };
    let result = client
        .claim(Duration::from_secs(2))
        .and_then(|()| client.hold()?.wait(Duration::from_secs_f64(a.timeout)));
    let code = match result {
        Ok(s) => {
            println!("nerve hold: holding: {}", line(&s));
            ExitCode::SUCCESS
        }
        Err(e) => failed("hold", e),
    };
    let _ = client.release();
    code
}

pub fn run_watch(a: &WatchArgs) -> ExitCode {
    let mut client = match connect(&a.target, "", true) {
        Ok(c) => c,
        Err(e) => return failed("watch", e),
    };
    let stop = match crate::common::stop_flag() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("nerve watch: {e}");
            return ExitCode::from(1);
        }
    };
    let tty = std::io::stdout().is_terminal();
    let until = a
        .seconds
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let every = if tty {
        Duration::from_millis(100)
    } else {
        Duration::from_secs(1)
    };
    let mut next = Instant::now();
    let (mut last_seq, mut last_change) = (None, Instant::now());
    let mut out = std::io::stdout();
    while !crate::common::stopped(&stop) && until.is_none_or(|u| Instant::now() < u) {
        match client.status() {
            Ok(Some(s)) => {
                if last_seq != Some(s.seq()) {
                    last_seq = Some(s.seq());
                    last_change = Instant::now();
                }
                if Instant::now() >= next {
                    next += every;
                    let text = line(&s);
                    let _ = if tty {
                        write!(out, "\r\x1b[2K{text}")
                    } else {
                        writeln!(out, "{text}")
                    };
                    let _ = out.flush();
                }
            }
            Ok(None) => {}
            Err(e) => return failed("watch", e),
        }
        if last_change.elapsed() > Duration::from_secs(2) {
            if tty {
                println!();
            }
            eprintln!(
                "nerve watch: no status for 2 s{}: the cell has ended or is stalled",
                last_seq.map_or(String::new(), |s| format!(" after seq {s}"))
            );
            return ExitCode::from(1);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    if tty {
        println!();
    }
    ExitCode::SUCCESS
}
