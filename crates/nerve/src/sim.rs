//! `nerve sim CELL.toml`: the offline run and its run directory.

use std::error::Error;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use nerve_config::CellConfig;
use nerve_report::{Summary, create_run_dir, metrics, plots};
use nerve_sim::{OfflineRun, run_offline};

use crate::report_table::print_summary;

pub fn run(
    cell_path: &Path,
    out: Option<&Path>,
    with_plots: bool,
) -> Result<ExitCode, Box<dyn Error>> {
    let cell = load_offline(cell_path)?;
    let started = Instant::now();
    let cycles = cell.timing.cycles().expect("checked by load_offline");
    // Progress roughly every 10 % on runs long enough to wait for.
    let show_progress = cycles >= 200_000;
    let run = run_offline(
        &cell,
        if show_progress { cycles / 10 } else { 0 },
        |done, total| {
            eprintln!(
                "  {:>3.0} %  {done}/{total} ticks  {:.1} s",
                100.0 * done as f64 / total as f64,
                started.elapsed().as_secs_f64()
            );
        },
    );
    let wall = started.elapsed();

    let summary = summarise(&cell, &run);
    let space = summary.tracking.space.clone();

    let dir = create_run_dir(out, Path::new(&cell.output.dir), &cell.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    let write = |name: &str, bytes: &[u8]| {
        std::fs::write(dir.join(name), bytes)
            .map_err(|e| format!("cannot write {}: {e}", dir.join(name).display()))
    };
    write("summary.json", summary.to_json().as_bytes())?;
    write("cell.toml", std::fs::read(cell_path)?.as_slice())?;
    let csv = std::fs::File::create(dir.join("timeseries.csv"))?;
    run.trace
        .write_csv(csv)
        .map_err(|e| format!("cannot write timeseries.csv: {e}"))?;
    if with_plots && run.trace.rows() > 0 {
        plots::write_plots(&run.trace, &space, &cell.name, &dir)?;
    }

    print_summary(&summary, &dir, Some(wall));
    match &run.error {
        None => Ok(ExitCode::SUCCESS),
        Some(e) => {
            eprintln!("error: the run stopped early: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

/// A cell for an offline run: valid, and with a length.
pub fn load_offline(path: &Path) -> Result<CellConfig, nerve_config::ConfigError> {
    let cell = CellConfig::load(path)?;
    let mut problems = cell.offline_problems();
    problems.extend(nerve_motion::problems(&cell));
    if problems.is_empty() {
        Ok(cell)
    } else {
        Err(nerve_config::ConfigError::invalid(path, problems))
    }
}

/// summary.json of an offline run.
pub fn summarise(cell: &CellConfig, run: &OfflineRun) -> Summary {
    let space = cell.controller.space.name();
    Summary {
        cell: cell.name.clone(),
        mode: "offline".into(),
        rate_hz: cell.timing.rate_hz,
        duration_s: cell.timing.duration_s,
        cycles: run.trace.tracked_rows() as u64,
        controller: cell.controller.kind.name().into(),
        tracking: metrics::tracking(
            &run.trace,
            space,
            cell.timing.duration_s.unwrap_or(f64::INFINITY),
            cell.output.settle_tolerance,
        ),
        torque: metrics::torque(&run.trace),
        model_error: metrics::model_error(
            &run.trace,
            cell.timing.duration_s.unwrap_or(f64::INFINITY),
        ),
        timing: None,
        deadline_misses: None,
        overruns: None,
        samples: None,
        plant_health: None,
        safe_stop: None,
        end: run.end.map(|(began, at_rest)| nerve_report::RunEndSummary {
            began_s: began as f64 / cell.timing.rate_hz,
            at_rest_s: at_rest.map(|k| k as f64 / cell.timing.rate_hz),
        }),
        error: run.error.as_ref().map(|e| e.to_string()),
    }
}

/// `nerve compare CELL...`: runs each cell offline and prints one markdown table row per cell
/// (what the README's comparison tables are made of). Writes no run directories.
pub fn compare(cells: &[std::path::PathBuf]) -> Result<ExitCode, Box<dyn Error>> {
    let configs = cells
        .iter()
        .map(|p| load_offline(p))
        .collect::<Result<Vec<_>, _>>()?;
    let header = ["cell", "controller"]
        .into_iter()
        .chain(METRIC_COLUMNS)
        .collect::<Vec<_>>();
    print!("{}", markdown_header(&header));
    let mut failed = false;
    for cell in &configs {
        let run = run_offline(cell, 0, |_, _| {});
        let s = summarise(cell, &run);
        let row: Vec<String> = [s.cell.clone(), s.controller.clone()]
            .into_iter()
            .chain(metric_cells(&s))
            .collect();
        println!("{}", markdown_row(&row));
        if let Some(e) = &s.error {
            eprintln!("error: {}: {e}", s.cell);
            failed = true;
        }
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// The metric columns of `nerve compare` (and `nerve sweep`), in order.
pub const METRIC_COLUMNS: [&str; 6] = [
    "rms",
    "rms, 2nd half",
    "settled at",
    "torque max / min per joint (N m)",
    "chatter (N m/tick)",
    "model error M, C, G (2nd half, % of truth)",
];

/// A run's values for [`METRIC_COLUMNS`].
pub fn metric_cells(s: &Summary) -> Vec<String> {
    let unit = if s.tracking.space == "task" {
        "m"
    } else {
        "rad"
    };
    let torques: Vec<String> = s
        .torque
        .max_nm
        .iter()
        .zip(&s.torque.min_nm)
        .map(|(max, min)| format!("{max:.1} / {min:.1}"))
        .collect();
    let settled = s
        .tracking
        .settle_s
        .map(|t| format!("{t:.2} s"))
        .unwrap_or_else(|| "never".into());
    let model = match &s.model_error {
        None => "n/a".to_owned(),
        Some(m) => [m.m_rms, m.c_rms, m.g_rms]
            .into_iter()
            .zip(m.relative())
            .map(|(abs, rel)| match rel {
                Some(rel) => format!("{} ({})", significant(abs), percent(rel)),
                None => significant(abs),
            })
            .collect::<Vec<_>>()
            .join(", "),
    };
    vec![
        format!("{:.2e} {unit}", s.tracking.rms),
        s.tracking
            .rms_second_half
            .map(|v| format!("{v:.2e} {unit}"))
            .unwrap_or_else(|| "n/a".into()),
        settled,
        torques.join(", "),
        format!("{:.3}", s.torque.chatter_nm),
        model,
    ]
}

/// Three significant digits, plain where that stays short: 0.572, 13.8, 1020, 4.51e-6.
fn significant(v: f64) -> String {
    let magnitude = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&magnitude) {
        let decimals = (2 - magnitude.log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.2e}")
    }
}

/// 0.0042 -> "0.4 %", 0.42 -> "42 %".
fn percent(fraction: f64) -> String {
    let p = 100.0 * fraction;
    if p < 10.0 {
        format!("{p:.1} %")
    } else {
        format!("{p:.0} %")
    }
}

/// A markdown table's header and separator lines.
pub fn markdown_header(columns: &[&str]) -> String {
    format!(
        "{}\n|{}\n",
        markdown_row(columns),
        "---|".repeat(columns.len())
    )
}

pub fn markdown_row(cells: &[impl AsRef<str>]) -> String {
    let cells: Vec<&str> = cells.iter().map(AsRef::as_ref).collect();
    format!("| {} |", cells.join(" | "))
}
