//! `nerve sweep CELL.toml --set KEY=V1,V2,... [--set ...]`: gain tuning offline.
//!
//! Every combination of the values is a cell: the file with the keys overridden in its parsed
//! (and `extends`-merged) TOML, then validated like any config, so a bad key or value is a
//! `file: key: problem` error before anything runs. The runs go in parallel on std threads:
//! the combinations are independent runs of about equal length with nothing to share, so
//! workers taking the next index from an atomic counter keep every core busy without a
//! thread-pool dependency (rayon's work stealing buys nothing here). The main thread owns the
//! progress display (an indicatif bar on a terminal, one plain line per finished run
//! otherwise) and the results. Output: the markdown table on stdout (the columns of
//! `nerve compare`, sorted by `--sort`), `sweep.csv` in the sweep's directory (CSV, not
//! markdown: one machine-readable number per column, for further analysis), and with two
//! swept keys `heatmap.png` of the sort metric.

use std::error::Error;
use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use clap::ValueEnum;
use indicatif::{ProgressBar, ProgressStyle};
use nerve_config::{CellConfig, ConfigError, Problem};
use nerve_report::plots::{HeatMap, write_heatmap};
use nerve_report::{Summary, create_run_dir};
use nerve_sim::run_offline;

use crate::sim::{METRIC_COLUMNS, markdown_header, markdown_row, metric_cells, summarise};

/// The metric rows are sorted by, ascending; runs without it (diverged, or no second half)
/// come last.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SortMetric {
    Rms,
    RmsSecondHalf,
    Max,
    Settle,
    Chatter,
    /// The largest |torque| over all joints.
    PeakTorque,
    MError,
    CError,
    GError,
}

impl SortMetric {
    fn of(self, s: &Summary) -> Option<f64> {
        if s.error.is_some() {
            return None;
        }
        let model = s.model_error.as_ref();
        match self {
            SortMetric::Rms => Some(s.tracking.rms),
            SortMetric::RmsSecondHalf => s.tracking.rms_second_half,
            SortMetric::Max => Some(s.tracking.max),
            SortMetric::Settle => s.tracking.settle_s,
            SortMetric::Chatter => Some(s.torque.chatter_nm),
            SortMetric::PeakTorque => s
                .torque
                .max_nm
                .iter()
                .chain(&s.torque.min_nm)
                .map(|v| v.abs())
                .reduce(f64::max),
            SortMetric::MError => model.map(|m| m.m_rms),
            SortMetric::CError => model.map(|m| m.c_rms),
            SortMetric::GError => model.map(|m| m.g_rms),
        }
    }

    /// The name and unit for the heat map's colour bar.
    fn label(self, space: &str) -> String {
        let (length, m, c, g) = if space == "task" {
            ("m", "kg", "kg/s", "N")
        } else {
            ("rad", "kg m²", "kg m²/s", "N m")
        };
        match self {
            SortMetric::Rms => format!("rms ({length})"),
            SortMetric::RmsSecondHalf => format!("rms, 2nd half ({length})"),
            SortMetric::Max => format!("max error ({length})"),
            SortMetric::Settle => "settled at (s)".into(),
            SortMetric::Chatter => "chatter (N m/tick)".into(),
            SortMetric::PeakTorque => "peak |torque| (N m)".into(),
            SortMetric::MError => format!("M error ({m})"),
            SortMetric::CError => format!("C error ({c})"),
            SortMetric::GError => format!("G error ({g})"),
        }
    }
}

/// One `--set KEY=V1,V2,...`: the key and its values as written and as TOML.
struct Axis {
    key: String,
    written: Vec<String>,
    values: Vec<toml::Value>,
}

/// Parses `--set` arguments; problems are named like a config's (`--set KEY: problem`).
fn parse_axes(sets: &[String]) -> Result<Vec<Axis>, Vec<Problem>> {
    let mut axes: Vec<Axis> = Vec::new();
    let mut problems = Vec::new();
    for set in sets {
        let Some((key, list)) = set.split_once('=') else {
            problems.push(Problem::new(
                format!("--set {set}"),
                "expected KEY=VALUE,VALUE,... (e.g. controller.k=10,20,30)",
            ));
            continue;
        };
        let key = key.trim().to_owned();
        if axes.iter().any(|a| a.key == key) {
            problems.push(Problem::new(
                &key,
                "swept twice: give its values in one --set",
            ));
            continue;
        }
        let written = split_top_level(list);
        let mut values = Vec::with_capacity(written.len());
        for w in &written {
            match toml_value(w) {
                Some(v) => values.push(v),
                None => problems.push(Problem::new(
                    &key,
                    format!("cannot read {w:?} as a TOML value (a number, a quoted string, true/false or an array)"),
                )),
            }
        }
        if written.iter().any(|w| w.is_empty()) {
            problems.push(Problem::new(&key, "an empty value in the list"));
        }
        axes.push(Axis {
            key,
            written,
            values,
        });
    }
    if axes.is_empty() && problems.is_empty() {
        problems.push(Problem::new(
            "--set",
            "nothing to sweep: give at least one --set KEY=V1,V2",
        ));
    }
    if problems.is_empty() {
        Ok(axes)
    } else {
        Err(problems)
    }
}

/// Splits `10,20,[1,2]` at the commas outside brackets and quotes.
fn split_top_level(list: &str) -> Vec<String> {
    let (mut parts, mut current) = (Vec::new(), String::new());
    let (mut depth, mut quoted) = (0i32, false);
    for ch in list.chars() {
        match ch {
            '"' => quoted = !quoted,
            '[' if !quoted => depth += 1,
            ']' if !quoted => depth -= 1,
            ',' if !quoted && depth == 0 => {
                parts.push(current.trim().to_owned());
                current.clear();
                continue;
            }
            _ => {}
        }
        current.push(ch);
    }
    parts.push(current.trim().to_owned());
    parts
}

/// A value as TOML writes it; a bare word (`sign`, `auto`) is taken as a string.
fn toml_value(text: &str) -> Option<toml::Value> {
    if let Ok(mut table) = format!("v = {text}").parse::<toml::Table>() {
        return table.remove("v");
    }
    let bare = !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    bare.then(|| toml::Value::String(text.to_owned()))
}

/// The combinations, last axis fastest: index i has value (i / stride_a) % len_a on axis a.
fn combinations(axes: &[Axis]) -> Vec<Vec<usize>> {
    let total: usize = axes.iter().map(|a| a.values.len()).product();
    (0..total)
        .map(|mut i| {
            let mut pick = vec![0; axes.len()];
            for (a, axis) in axes.iter().enumerate().rev() {
                pick[a] = i % axis.values.len();
                i /= axis.values.len();
            }
            pick
        })
        .collect()
}

pub struct SweepArgs<'a> {
    pub cell: &'a Path,
    pub sets: &'a [String],
    pub sort: SortMetric,
    pub out: Option<&'a Path>,
    pub jobs: Option<usize>,
}

pub fn run(args: SweepArgs<'_>) -> Result<ExitCode, Box<dyn Error>> {
    let invalid = |problems| ConfigError::Invalid {
        file: args.cell.to_owned(),
        problems,
    };
    let axes = parse_axes(args.sets).map_err(invalid)?;
    let picks = combinations(&axes);

    // Every combination is loaded and validated before anything runs; each distinct problem
    // is reported once.
    let mut cells = Vec::with_capacity(picks.len());
    let mut problems: Vec<String> = Vec::new();
    for pick in &picks {
        let overrides: Vec<(String, toml::Value)> = axes
            .iter()
            .zip(pick)
            .map(|(axis, &i)| (axis.key.clone(), axis.values[i].clone()))
            .collect();
        let offline = |cell: CellConfig| {
            let mut problems = cell.offline_problems();
            problems.extend(nerve_motion::problems(&cell));
            if problems.is_empty() {
                Ok(cell)
            } else {
                Err(nerve_config::ConfigError::invalid(args.cell, problems))
            }
        };
        match CellConfig::load_with(args.cell, &overrides).and_then(offline) {
            Ok(cell) => cells.push(cell),
            Err(e) => {
                for line in e.to_string().lines() {
                    if !problems.iter().any(|p| p == line) {
                        problems.push(line.to_owned());
                    }
                }
            }
        }
    }
    if !problems.is_empty() {
        return Err(problems.join("\n").into());
    }

    let threads = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, cells.len());
    let started = Instant::now();
    let summaries = run_parallel(&cells, threads, |i| describe(&axes, &picks[i]));
    let wall = started.elapsed();

    // Sorted by the metric, ties and missing values in grid order.
    let mut order: Vec<usize> = (0..cells.len()).collect();
    order.sort_by(|&a, &b| {
        let key = |i: usize| args.sort.of(&summaries[i]).unwrap_or(f64::INFINITY);
        key(a).total_cmp(&key(b))
    });

    let header: Vec<&str> = axes
        .iter()
        .map(|a| a.key.as_str())
        .chain(METRIC_COLUMNS)
        .collect();
    print!("{}", markdown_header(&header));
    for &i in &order {
        let row: Vec<String> = axes
            .iter()
            .zip(&picks[i])
            .map(|(axis, &v)| axis.written[v].clone())
            .chain(metric_cells(&summaries[i]))
            .collect();
        println!("{}", markdown_row(&row));
    }

    let base = &cells[0];
    let dir = create_run_dir(
        args.out,
        Path::new(&base.output.dir),
        &format!("{}-sweep", base.name),
    )
    .map_err(|e| format!("cannot create the sweep directory: {e}"))?;
    let csv_path = dir.join("sweep.csv");
    std::fs::write(&csv_path, csv(&axes, &picks, &summaries, &order))
        .map_err(|e| format!("cannot write {}: {e}", csv_path.display()))?;
    let mut written = vec![csv_path];
    if axes.len() == 2 {
        let values: Vec<Option<f64>> = summaries.iter().map(|s| args.sort.of(s)).collect();
        // combinations() runs the last axis fastest: it is the x axis (columns).
        let map = HeatMap {
            x_label: &axes[1].key,
            x_values: &axes[1].written,
            y_label: &axes[0].key,
            y_values: &axes[0].written,
            values: &values,
            metric: &args.sort.label(&summaries[0].tracking.space),
        };
        let title = format!(
            "{}: {}",
            base.name,
            args.sort.label(&summaries[0].tracking.space)
        );
        written.push(write_heatmap(&map, &title, &dir.join("heatmap.png"))?);
    }
    let failed = summaries.iter().filter(|s| s.error.is_some()).count();
    eprintln!(
        "{} runs on {threads} threads in {:.2} s wall{}; wrote {}",
        cells.len(),
        wall.as_secs_f64(),
        if failed > 0 {
            format!(" ({failed} stopped early)")
        } else {
            String::new()
        },
        written
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(ExitCode::SUCCESS)
}

/// `controller.k=10, controller.lambda=5`.
fn describe(axes: &[Axis], pick: &[usize]) -> String {
    axes.iter()
        .zip(pick)
        .map(|(axis, &v)| format!("{}={}", axis.key, axis.written[v]))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Runs every cell offline on `threads` workers; the summaries come back in the cells' order.
fn run_parallel(
    cells: &[CellConfig],
    threads: usize,
    describe: impl Fn(usize) -> String,
) -> Vec<Summary> {
    let next = AtomicUsize::new(0);
    let (done, results) = mpsc::channel::<(usize, Summary)>();
    let mut summaries: Vec<Option<Summary>> = vec![None; cells.len()];
    let progress = Progress::new(cells.len());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            let (next, done) = (&next, done.clone());
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(cell) = cells.get(i) else { break };
                    let run = run_offline(cell, 0, |_, _| {});
                    if done.send((i, summarise(cell, &run))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(done);
        for (i, summary) in results {
            progress.finished(&describe(i), &summary);
            summaries[i] = Some(summary);
        }
    });
    progress.clear();
    summaries
        .into_iter()
        .map(|s| s.expect("every worker reports its run"))
        .collect()
}

/// A bar on a terminal; otherwise one line per finished run, so logs stay readable.
struct Progress {
    bar: Option<ProgressBar>,
    total: usize,
    count: std::cell::Cell<usize>,
}

impl Progress {
    fn new(total: usize) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {elapsed}  {msg}")
                    .expect("a valid template"),
            );
            bar
        });
        Self {
            bar,
            total,
            count: std::cell::Cell::new(0),
        }
    }

    fn finished(&self, what: &str, s: &Summary) {
        self.count.set(self.count.get() + 1);
        let result = match (&s.error, s.tracking.rms_second_half) {
            (Some(e), _) => format!("stopped early: {e}"),
            (None, Some(v)) => format!("rms 2nd half {v:.3e}"),
            (None, None) => "no second half".into(),
        };
        match &self.bar {
            Some(bar) => {
                bar.set_message(format!("{what}: {result}"));
                bar.inc(1);
            }
            None => eprintln!(
                "sweep {}/{}: {what}: {result}",
                self.count.get(),
                self.total
            ),
        }
    }

    fn clear(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// sweep.csv: the swept values and every metric as plain numbers, in the table's order.
fn csv(axes: &[Axis], picks: &[Vec<usize>], summaries: &[Summary], order: &[usize]) -> String {
    let joints = summaries[0].torque.max_nm.len();
    let mut header: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
    header.extend(
        ["rms", "rms_second_half", "max", "settle_s", "chatter_nm"]
            .iter()
            .map(|s| s.to_string()),
    );
    for j in 1..=joints {
        header.push(format!("torque_max_nm{j}"));
        header.push(format!("torque_min_nm{j}"));
    }
    header.extend(
        [
            "m_rms",
            "c_rms",
            "g_rms",
            "m_true_rms",
            "c_true_rms",
            "g_true_rms",
            "error",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    let number = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    let quote = |s: &str| {
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_owned()
        }
    };
    let mut out = header.join(",") + "\n";
    for &i in order {
        let s = &summaries[i];
        let mut row: Vec<String> = axes
            .iter()
            .zip(&picks[i])
            .map(|(axis, &v)| quote(&axis.written[v]))
            .collect();
        let t = &s.tracking;
        row.extend(
            [
                Some(t.rms),
                t.rms_second_half,
                Some(t.max),
                t.settle_s,
                Some(s.torque.chatter_nm),
            ]
            .map(number),
        );
        for (max, min) in s.torque.max_nm.iter().zip(&s.torque.min_nm) {
            row.push(max.to_string());
            row.push(min.to_string());
        }
        let m = s.model_error.as_ref();
        row.extend(
            [
                m.map(|m| m.m_rms),
                m.map(|m| m.c_rms),
                m.map(|m| m.g_rms),
                m.map(|m| m.m_true_rms),
                m.map(|m| m.c_true_rms),
                m.map(|m| m.g_true_rms),
            ]
            .map(number),
        );
        row.push(quote(s.error.as_deref().unwrap_or("")));
        out += &row.join(",");
        out.push('\n');
    }
    out
}
