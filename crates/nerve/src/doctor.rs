//! `nerve doctor [CELL.toml] [--json] [--seconds S]`: can this machine run this cell?
//!
//! Translates the cell into what it needs from the machine (a `nerve_rt::probe::Request`),
//! runs the probe's read-only checks and its measurement, and prints one line per check
//! (or one JSON object). Exit 0 when the cell can run as configured, [`CANNOT_RUN`] when it
//! cannot (the failing lines say why), 1 for errors such as an unreadable cell.

use std::path::Path;
use std::process::ExitCode;

use nerve_config::{CellConfig, LoopMode, ProcessLoopConfig, WaitKind};
use nerve_rt::probe::{self, Process, Request};

/// Exit status when some check fails (2 is clap's usage error; 1 is an error of nerve's).
pub const CANNOT_RUN: u8 = 3;

/// The cell judged without a file: the paper cell (1 kHz, plant priority 80, deadline
/// fraction 0.8, safe stop after 10 misses, 10 s).
const PAPER_CELL: &str = include_str!("../../../configs/paper-two-link.toml");

/// Longest measurement accepted (its samples are kept in memory: 8 bytes a cycle).
const MAX_SECONDS: f64 = 3600.0;

pub fn run(cell: Option<&Path>, json: bool, seconds: f64) -> Result<ExitCode, String> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= MAX_SECONDS) {
        return Err(format!(
            "--seconds must be more than 0 and at most {MAX_SECONDS}, got {seconds}"
        ));
    }
    let cell = match cell {
        Some(path) => CellConfig::load(path).map_err(|e| e.to_string())?,
        None => CellConfig::parse(PAPER_CELL, "paper-two-link")
            .map_err(|problems| format!("the built-in paper cell does not parse: {problems:?}"))?,
    };
    let request = request(&cell);
    // Lockstep has no clock and no deadlines: there is nothing to measure.
    let measure = (cell.timing.mode == LoopMode::Realtime).then_some(seconds);
    if let Some(s) = measure {
        let plant = &request.processes[0];
        eprintln!(
            "nerve doctor: measuring wake-ups for {s} s at {} Hz, {} ...",
            request.rate_hz,
            plant
                .priority
                .map_or("normal scheduling".to_owned(), |p| format!(
                    "SCHED_FIFO {p}{}",
                    plant
                        .cpu
                        .map(|c| format!(" on CPU {c}"))
                        .unwrap_or_default()
                ))
        );
    } else {
        eprintln!("nerve doctor: lockstep cell: no clock, no deadlines, nothing to measure");
    }
    let assessment = probe::assess(&request, measure);
    if json {
        let value = serde_json::json!({
            "cell": request.cell,
            "verdict": assessment.verdict(),
            "can_run": assessment.can_run(),
            "exit_code": if assessment.can_run() { 0 } else { CANNOT_RUN },
            "one_line": assessment.one_line(),
            "request": assessment.request,
            "checks": assessment.checks,
            "measurement": assessment.measurement,
            "measurement_error": assessment.measurement_error,
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&value).expect("serialises")
        );
    } else {
        println!("{assessment}");
    }
    Ok(if assessment.can_run() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(CANNOT_RUN)
    })
}

/// What `cell` needs from the machine: its rate, deadline and miss budget, and per process
/// the priority, CPU and wait its loop thread uses (lockstep applies no priorities).
pub fn request(cell: &CellConfig) -> Request {
    let realtime = cell.timing.mode == LoopMode::Realtime;
    let process = |name: &str, p: &ProcessLoopConfig| Process {
        name: name.to_owned(),
        priority: if realtime { p.priority } else { None },
        cpu: p.cpu,
        spins: realtime && p.wait == WaitKind::Spin,
    };
    Request {
        cell: cell.name.clone(),
        rate_hz: cell.timing.rate_hz,
        deadline_fraction: cell.plant.deadline_fraction,
        max_missed_cycles: cell.plant.max_missed_cycles,
        duration_s: cell.timing.duration_s,
        // The plant first: it runs the clock, and the measurement takes its settings.
        processes: vec![
            process("plant", &cell.timing.plant),
            process("controller", &cell.timing.controller),
            process("supervisor", &cell.timing.supervisor),
        ],
        lock_memory: cell.timing.lock_memory,
        dma_latency: cell.timing.dma_latency,
        require_rt: cell.timing.require_rt,
    }
}
