//! One measured quantity of one side (nerve or a baseline) across the bench's windows: an
//! HdrHistogram over the whole run and an interval log with one interval per window
//! (`<figure>/<name>.hlog`), so the log shows the interleaving; and the figure's percentile
//! plot from several series.

use std::path::{Path, PathBuf};

use nerve_report::TimingSummary;
use nerve_report::plots::{LatencyCurve, write_latency_plot};
use nerve_supervisor::histograms::{IntervalLogs, IntervalSet, TimingHistograms};

pub struct Series {
    /// The log's file stem and the histogram's name.
    pub name: &'static str,
    /// What the plot's legend calls it.
    pub legend: String,
    hist: TimingHistograms,
    spare: IntervalSet,
    log: IntervalLogs,
}

impl Series {
    /// `<dir>/<name>.hlog`; `start_unix_s` is the bench's start, which interval times count
    /// from.
    pub fn create(
        dir: &Path,
        name: &'static str,
        legend: &str,
        start_unix_s: f64,
    ) -> Result<Self, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let hist = TimingHistograms::new(&[name]);
        let spare = hist.spare_intervals();
        let log = IntervalLogs::create(dir, &[name], start_unix_s).map_err(|e| e.to_string())?;
        Ok(Self {
            name,
            legend: legend.to_owned(),
            hist,
            spare,
            log,
        })
    }

    pub fn record(&mut self, ns: u64) {
        self.hist.record(0, ns);
    }

    /// Ends a window that began `start_s` after the bench started and lasted `seconds`: its
    /// values become one interval of the log.
    pub fn end_window(&mut self, start_s: f64, seconds: f64) -> Result<(), String> {
        self.hist.swap_intervals(&mut self.spare);
        self.log
            .write_interval(&mut self.spare, start_s.max(0.0), seconds.max(0.0))
            .and_then(|()| self.log.flush())
            .map_err(|e| e.to_string())
    }

    pub fn summary(&self) -> TimingSummary {
        self.hist
            .summary()
            .into_values()
            .next()
            .expect("one histogram per series")
    }

    pub fn curve(&self) -> Vec<(f64, u64)> {
        self.hist.percentile_curve(0)
    }
}

/// `<dir>/latency.png` with one line per series that has values.
pub fn plot(dir: &Path, title: &str, series: &[&Series]) -> Result<PathBuf, String> {
    let curves: Vec<(&str, Vec<(f64, u64)>)> = series
        .iter()
        .map(|s| (s.legend.as_str(), s.curve()))
        .collect();
    let lines: Vec<LatencyCurve> = curves
        .iter()
        .map(|(name, points)| LatencyCurve { name, points })
        .collect();
    write_latency_plot(&lines, title, dir).map_err(|e| e.to_string())
}
