//! Loop-timing histograms and their HdrHistogram interval logs.
//!
//! The control loop measures a handful of durations every cycle (wake latency, cycle period,
//! round trip, controller compute, ...). [`TimingHistograms`] records them into HdrHistograms,
//! one pair per name:
//!
//! - a *whole-run* histogram, summarised once at the end into summary.json
//!   ([`TimingHistograms::summary`]) and, for the latency plot, into its percentile
//!   distribution ([`TimingHistograms::percentile_curve`]);
//! - an *interval* histogram, written out and reset about once a second by [`IntervalLogs`], so
//!   that a run leaves `<name>.hlog` files showing how the latency evolved over time.
//!
//! # Recording is real-time safe
//!
//! [`TimingHistograms::record`] runs inside the control cycle, so it must neither allocate nor
//! panic nor take unbounded time. Every histogram is therefore created up front with fixed
//! bounds (1 ns ..= 10 s, 3 significant digits) and auto-resize off, which makes a record an
//! index computation and two counter increments. Values above 10 s are clamped to 10 s (so they
//! still show up, as "at least 10 s", in the percentiles and the max) and counted per name in
//! [`TimingHistograms::saturated`], so a clamp is never silent. An index that names no
//! histogram is ignored rather than panicking. The count arrays (about 200 KiB per histogram)
//! are written once at construction so their pages are already mapped before the loop starts
//! and the first record of a value in a new range does not page-fault.
//!
//! # Interval logs
//!
//! [`IntervalLogs`] writes the standard HdrHistogram interval log (the format of Java's
//! `HistogramLogWriter`, read by `HistogramLogProcessor`, HistogramLogAnalyzer and hdrhistogram's
//! own `IntervalLogIterator`):
//!
//! ```text
//! #[Logged with nerve-supervisor 0.1.0, histogram "wake_latency", values in nanoseconds]
//! #[Histogram log format version 1.3]
//! #[StartTime: 1700000000.123 (seconds since epoch)]
//! #[BaseTime: 1700000000.123 (seconds since epoch)]
//! "StartTimestamp","Interval_Length","Interval_Max","Interval_Compressed_Histogram"
//! 0.000,1.000,10007.000,HISTFAAAACV4nJNpmSzMwMDAwgABzFCaEYiZQrifMNh/gAgcdr7ADwBcmAWo
//! 1.000,1.000,20015.000,HISTFAAAACV4nJNpmSzMwMDAwgABzFCaEYiZQrifMNh/gAgcDl4gDwBceAWY
//! ```
//!
//! Each interval line holds a V2 deflate-compressed histogram, untagged (Java's log processor
//! skips tagged intervals unless asked for a tag, and each file holds one histogram anyway).
//! Interval timestamps are seconds relative to the run start, which is written as both
//! StartTime and BaseTime so readers need no heuristic to tell deltas from absolute times.
//! `Interval_Max` is in nanoseconds, unscaled (Java's writer divides it by 10^6 by default; the
//! column is informational only and readers decode the histogram itself).
//!
//! Writing an interval serialises, compresses and allocates; it is meant for once a second,
//! outside the control cycle.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, IntervalLogWriterError};
use nerve_report::TimingSummary;

/// Lowest discernible value: 1 ns.
const LOWEST_NS: u64 = 1;
/// Highest trackable value: 10 s. Anything longer is clamped and counted as saturated.
const HIGHEST_NS: u64 = 10_000_000_000;
/// Significant decimal digits: values are resolved to within 1 part in 1000.
const SIGNIFICANT_DIGITS: u8 = 3;

/// Percentile ticks per halving of the distance to 100%: HdrHistogram's standard
/// percentile-distribution output (the .hgrm files its plotter reads) uses 5.
const PERCENTILE_TICKS_PER_HALF_DISTANCE: u32 = 5;

/// The legend line Java's `HistogramLogWriter` writes after the headers.
const LEGEND: &str =
    "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\"\n";

/// The histograms of one measured quantity.
struct Timing {
    whole_run: Histogram<u64>,
    interval: Histogram<u64>,
    /// Values that exceeded [`HIGHEST_NS`] and were recorded as [`HIGHEST_NS`].
    saturated: u64,
}

impl Timing {
    fn new() -> Self {
        Timing {
            whole_run: fixed_histogram(),
            interval: fixed_histogram(),
            saturated: 0,
        }
    }
}

/// A histogram over 1 ns ..= 10 s that never resizes, with its count pages already touched.
fn fixed_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGNIFICANT_DIGITS)
        .expect("constant bounds are valid");
    // new_with_bounds already leaves auto-resize off; say so explicitly because record()'s
    // no-allocation guarantee depends on it.
    h.auto(false);
    // The counts come from a zeroed allocation, whose pages the kernel maps lazily. reset()
    // writes every count, so the page faults happen here rather than in the control loop.
    h.reset();
    h
}

/// Loop-timing histograms, by name; values are nanoseconds. See the [module docs](self).
pub struct TimingHistograms {
    names: Vec<&'static str>,
    timings: Vec<Timing>,
}

impl TimingHistograms {
    /// One whole-run and one interval histogram per name, e.g. `["wake_latency",
    /// "cycle_period", "roundtrip", "controller_compute"]`. Each covers 1 ns ..= 10 s with 3
    /// significant digits and never resizes. Allocates; call before the control loop.
    pub fn new(names: &[&'static str]) -> Self {
        TimingHistograms {
            names: names.to_vec(),
            timings: names.iter().map(|_| Timing::new()).collect(),
        }
    }

    /// Records `value_ns` into histogram `index` (an index into [`names`](Self::names)), both
    /// the whole-run and the current interval one.
    ///
    /// Never allocates and never panics: a value above 10 s is recorded as 10 s and counted in
    /// [`saturated`](Self::saturated); an `index` out of range is ignored.
    #[inline]
    pub fn record(&mut self, index: usize, value_ns: u64) {
        let Some(timing) = self.timings.get_mut(index) else {
            return;
        };
        let value = if value_ns > HIGHEST_NS {
            timing.saturated += 1;
            HIGHEST_NS
        } else {
            value_ns
        };
        // The value is in range now, so this is a plain counter increment; saturating_record
        // (rather than record + unwrap) keeps even a bug in that reasoning from panicking.
        timing.whole_run.saturating_record(value);
        timing.interval.saturating_record(value);
    }

    /// How many values recorded into histogram `index` were above 10 s and clamped to it
    /// (0 for an index out of range).
    pub fn saturated(&self, index: usize) -> u64 {
        self.timings.get(index).map_or(0, |t| t.saturated)
    }

    /// Whole-run summary per name (count, p50, p90, p99, p99.9, max), for summary.json.
    ///
    /// Percentiles and max are HdrHistogram's "highest equivalent value" of their bucket, so
    /// they are at most 0.1% above the recorded value. An empty histogram gives all zeros.
    pub fn summary(&self) -> BTreeMap<String, TimingSummary> {
        self.names
            .iter()
            .zip(&self.timings)
            .map(|(name, timing)| {
                let h = &timing.whole_run;
                let summary = TimingSummary {
                    count: h.len(),
                    p50_ns: h.value_at_quantile(0.5),
                    p90_ns: h.value_at_quantile(0.9),
                    p99_ns: h.value_at_quantile(0.99),
                    p999_ns: h.value_at_quantile(0.999),
                    max_ns: h.max(),
                };
                (name.to_string(), summary)
            })
            .collect()
    }

    /// The whole-run percentile distribution of histogram `index`: (percentile in 0..100, value
    /// in ns) points at HdrHistogram's standard percentile ticks (`iter_quantiles` with 5 ticks
    /// per half distance, as Java's `outputPercentileDistribution` prints them), ending at the
    /// max. Empty for an empty histogram or a bad index. Allocates: call after the loop.
    ///
    /// Percentiles are the ticks iterated to, strictly increasing from 0 to 100; values are the
    /// highest equivalent value of their bucket (at most 0.1% above the recorded value), like
    /// [`summary`](Self::summary)'s.
    pub fn percentile_curve(&self, index: usize) -> Vec<(f64, u64)> {
        let Some(timing) = self.timings.get(index) else {
            return Vec::new();
        };
        let h = &timing.whole_run;
        if h.is_empty() {
            return Vec::new();
        }
        h.iter_quantiles(PERCENTILE_TICKS_PER_HALF_DISTANCE)
            .map(|v| (100.0 * v.quantile_iterated_to(), v.value_iterated_to()))
            .collect()
    }

    /// The names given to [`new`](Self::new), in order; `record`'s index is into this.
    pub fn names(&self) -> &[&'static str] {
        &self.names
    }

    /// An empty set of interval histograms shaped like these, to trade with
    /// [`swap_intervals`](Self::swap_intervals). Allocates: make it at set-up.
    pub fn spare_intervals(&self) -> IntervalSet {
        IntervalSet {
            names: self.names.clone(),
            hists: self.names.iter().map(|_| fixed_histogram()).collect(),
        }
    }

    /// Adds an interval's histograms (handed over by another instance's
    /// [`swap_intervals`](Self::swap_intervals)) to these whole-run ones: how a thread that
    /// only receives the intervals keeps the run's figures (for a periodic summary).
    pub fn absorb(&mut self, set: &IntervalSet) {
        for (timing, h) in self.timings.iter_mut().zip(&set.hists) {
            // Same bounds on both sides: adding cannot fail.
            let _ = timing.whole_run.add(h);
        }
    }

    /// Hands this interval's histograms over in `spare` and goes on recording into the
    /// (reset) ones it held: pointer swaps, no allocation, so the loop thread can end an
    /// interval and leave the writing to another thread.
    pub fn swap_intervals(&mut self, spare: &mut IntervalSet) {
        for (timing, h) in self.timings.iter_mut().zip(&mut spare.hists) {
            std::mem::swap(&mut timing.interval, h);
        }
    }
}

/// One interval's histograms, on their way to the interval logs.
pub struct IntervalSet {
    names: Vec<&'static str>,
    hists: Vec<Histogram<u64>>,
}

/// One HdrHistogram interval log file per histogram, `<dir>/<name>.hlog`. See the
/// [module docs](self) for the format.
pub struct IntervalLogs {
    files: Vec<LogFile>,
    /// Reused across intervals and files: it keeps its scratch buffers.
    serializer: V2DeflateSerializer,
}

struct LogFile {
    name: &'static str,
    path: PathBuf,
    out: BufWriter<File>,
}

impl IntervalLogs {
    /// Creates (or truncates) `<dir>/<name>.hlog` for every name and writes the log headers.
    /// `dir` must exist. `start_time_s` is the run start in Unix epoch seconds; interval
    /// timestamps given to [`write_interval`](Self::write_interval) are relative to it.
    ///
    /// Errors name the file that failed.
    pub fn create(dir: &Path, names: &[&'static str], start_time_s: f64) -> io::Result<Self> {
        let start_time = epoch_seconds_to_system_time(start_time_s).ok_or_else(|| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("interval log start time {start_time_s} s is not a time after 1970"),
            )
        })?;
        let mut serializer = V2DeflateSerializer::new();
        let mut files = Vec::with_capacity(names.len());
        for &name in names {
            let path = dir.join(format!("{name}.hlog"));
            let file = File::create(&path).map_err(|e| in_file(&path, e))?;
            let mut out = BufWriter::new(file);
            write_header(&mut out, &mut serializer, name, start_time)
                .map_err(|e| in_file(&path, e))?;
            files.push(LogFile { name, path, out });
        }
        Ok(IntervalLogs { files, serializer })
    }

    /// Appends the interval `[interval_start_s, interval_start_s + duration_s]` (seconds since
    /// the start time) from each histogram of `set` (handed over by
    /// [`TimingHistograms::swap_intervals`]) to its file, then resets them, ready to be traded
    /// back. `set` must have the names these logs were created with.
    ///
    /// The histograms are reset even if a write fails, so that the next interval
    /// holds only its own values; the first error is returned, naming its file.
    pub fn write_interval(
        &mut self,
        set: &mut IntervalSet,
        interval_start_s: f64,
        duration_s: f64,
    ) -> io::Result<()> {
        let our_names = self.files.iter().map(|f| f.name);
        if !our_names.eq(set.names.iter().copied()) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "interval logs are for {:?} but the histograms are {:?}",
                    self.files.iter().map(|f| f.name).collect::<Vec<_>>(),
                    set.names
                ),
            ));
        }
        let start = seconds_to_duration("interval start", interval_start_s)?;
        let duration = seconds_to_duration("interval duration", duration_s)?;

        let mut result = Ok(());
        for (file, h) in self.files.iter_mut().zip(&mut set.hists) {
            if result.is_ok() {
                result = IntervalLogWriterBuilder::new()
                    .begin_log_with(&mut file.out, &mut self.serializer)
                    .and_then(|mut log| {
                        log.write_histogram(h, start, duration, None)
                            .map_err(log_writer_error)
                    })
                    .map_err(|e| in_file(&file.path, e));
            }
            h.reset();
        }
        result
    }

    pub fn flush(&mut self) -> io::Result<()> {
        for file in &mut self.files {
            file.out.flush().map_err(|e| in_file(&file.path, e))?;
        }
        Ok(())
    }
}

/// The header lines Java's `HistogramLogWriter` writes (comment, format version, StartTime,
/// BaseTime) plus the legend line, which hdrhistogram's writer leaves out.
fn write_header(
    out: &mut BufWriter<File>,
    serializer: &mut V2DeflateSerializer,
    name: &str,
    start_time: SystemTime,
) -> io::Result<()> {
    IntervalLogWriterBuilder::new()
        .add_comment(&format!(
            "[Logged with nerve-supervisor {}, histogram \"{name}\", values in nanoseconds]",
            env!("CARGO_PKG_VERSION")
        ))
        .add_comment("[Histogram log format version 1.3]")
        .with_start_time(start_time)
        .with_base_time(start_time)
        .begin_log_with(out, serializer)?;
    out.write_all(LEGEND.as_bytes())
}

fn epoch_seconds_to_system_time(seconds: f64) -> Option<SystemTime> {
    let since_epoch = Duration::try_from_secs_f64(seconds).ok()?;
    UNIX_EPOCH.checked_add(since_epoch)
}

fn seconds_to_duration(what: &str, seconds: f64) -> io::Result<Duration> {
    Duration::try_from_secs_f64(seconds).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{what} {seconds} s is not a non-negative number of seconds"),
        )
    })
}

fn log_writer_error<E>(e: IntervalLogWriterError<E>) -> io::Error
where
    E: std::error::Error + Send + Sync + 'static,
{
    match e {
        IntervalLogWriterError::IoError(e) => e,
        IntervalLogWriterError::SerializeError(e) => io::Error::other(e),
    }
}

/// Prefixes an error with the file it happened in, keeping its kind.
fn in_file(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}
