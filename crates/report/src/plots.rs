//! PNG figures of a run, drawn from its [`Trace`] with plotters.
//!
//! [`write_plots`] writes three figures into a directory:
//!
//! - `tracking.png` (1600 x 1200), like the paper's figure 4, a 2 x 2 grid:
//!   (a) actual positions against the reference for each axis of the controller's space
//!   (x1, x2 in m in task space; q1..qn in rad in joint space), (b) the same for velocities,
//!   (c) the joint torques in N m, and (d) in task space the end-effector path against the
//!   reference path with equal axis scales, or in joint space the per-axis tracking error;
//! - `error.png` (1600 x 800): the tracking error norm ‖e‖ over time on a log axis, in m or
//!   rad, clamped below at [`ERROR_FLOOR`] so zeros stay drawable;
//! - `estimates.png` (1600 x 1200): the Frobenius norms of the controller's M, C and G
//!   estimates against the plant's true ones, one panel each.
//!
//! [`write_latency_plot`] writes a fourth figure for real-time runs:
//!
//! - `latency.png` (1600 x 800): the loop-timing percentile distributions (e.g. from
//!   nerve-supervisor's `TimingHistograms::percentile_curve`) as HdrHistogram plots them, with
//!   the percentile on a log scale of 1/(1 − p) so the tail from 90% to 99.999% gets most of the
//!   width, and the latency in µs on a log axis; one line per measured quantity.
//!
//! [`write_heatmap`] draws one metric over a grid of two swept settings (`nerve sweep`): one
//! cell per combination, coloured on a log scale when the values are positive, each labelled
//! with its value, and a colour bar.
//!
//! Reference lines are dashed, actual lines solid, in the same colour per axis. Long traces are
//! reduced to at most [`MAX_POINTS`] points per line before drawing, keeping each bucket's
//! minimum and maximum so spikes survive. Text uses DejaVu Sans, embedded in the crate and
//! registered with plotters' `ab_glyph` font table, so no system font libraries are needed.

use std::error::Error;
use std::fs::{self, File};
use std::io;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::ranged1d::SegmentValue;
use plotters::data::float::FloatPrettyPrinter;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::register_font;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::trace::{Field, Trace};

/// The most points drawn per line; longer series are reduced to this.
pub const MAX_POINTS: usize = 4000;

/// Smallest error norm drawn on the log axis; smaller values (including 0) are raised to it.
pub const ERROR_FLOOR: f64 = 1e-12;

/// Highest percentile drawn in `latency.png`: the last point of a distribution is at 100%,
/// where 1/(1 − p) is infinite, so it is drawn here, one decade past the 99.999% tick.
pub const LATENCY_MAX_PERCENTILE: f64 = 99.9999;

/// Smallest latency drawn on `latency.png`'s log axis, in µs; smaller values (0 ns) are raised
/// to it.
pub const LATENCY_FLOOR_US: f64 = 0.001;

/// Why the figures could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot plot an empty trace (0 rows)")]
    EmptyTrace,
    #[error("unknown space {0:?}: expected \"task\" or \"joint\"")]
    UnknownSpace(String),
    #[error("the end-effector path needs a task space of dimension 2, the trace has {0}")]
    TaskDim(usize),
    #[error("no latency curve has any points to plot")]
    NoLatencyData,
    #[error("a heat map of {columns} x {rows} cells needs {} values, got {got}", columns * rows)]
    HeatMapShape {
        columns: usize,
        rows: usize,
        got: usize,
    },
    #[error("the bundled font {FONT_FILE} could not be loaded")]
    Font,
    #[error("cannot write {}: {source}", .path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("cannot draw {}: {reason}", .path.display())]
    Draw { path: PathBuf, reason: String },
}

/// Writes `tracking.png`, `error.png` and `estimates.png` into `dir` (created if missing) and
/// returns their paths in that order.
///
/// `space` is the controller's space, `"task"` or `"joint"`: it picks the axis names, units
/// and panel (d) of the tracking figure. `title` heads every figure.
pub fn write_plots(
    trace: &Trace,
    space: &str,
    title: &str,
    dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    let space = Space::parse(space)?;
    if trace.rows() == 0 {
        return Err(PlotError::EmptyTrace);
    }
    if space == Space::Task && trace.dim() != 2 {
        return Err(PlotError::TaskDim(trace.dim()));
    }
    ensure_font()?;
    create_dir(dir)?;

    let data = Data::new(trace, space);
    let figures: [(&str, (u32, u32), Figure); 3] = [
        ("tracking.png", (1600, 1200), draw_tracking),
        ("error.png", (1600, 800), draw_error),
        ("estimates.png", (1600, 1200), draw_estimates),
    ];
    let mut paths = Vec::with_capacity(figures.len());
    for (name, size, draw) in figures {
        let path = dir.join(name);
        render(&path, size, title, |area| draw(area, &data))?;
        paths.push(path);
    }
    Ok(paths)
}

/// One line of `latency.png`: a measured quantity and its percentile distribution.
pub struct LatencyCurve<'a> {
    /// The legend entry, e.g. `"wake_latency"`.
    pub name: &'a str,
    /// (percentile in 0..=100, latency in ns) in increasing percentile, as
    /// `TimingHistograms::percentile_curve` gives them.
    pub points: &'a [(f64, u64)],
}

/// Writes `<dir>/latency.png` (`dir` is created if missing) and returns its path: one line per
/// curve, x = percentile on HdrHistogram's log scale (1/(1 − p/100), ticks 0%, 90%, 99%, ...,
/// 99.999%), y = latency in µs on a log axis, a legend with the names, and `title` on top.
///
/// Curves without points are skipped (a quantity that was never measured); if all are empty
/// it is an error, [`PlotError::NoLatencyData`], and nothing is written. Percentiles above
/// [`LATENCY_MAX_PERCENTILE`] are drawn at it and latencies below [`LATENCY_FLOOR_US`] at it.
pub fn write_latency_plot(
    curves: &[LatencyCurve<'_>],
    title: &str,
    dir: &Path,
) -> Result<PathBuf, PlotError> {
    let lines = latency_lines(curves);
    if lines.is_empty() {
        return Err(PlotError::NoLatencyData);
    }
    ensure_font()?;
    create_dir(dir)?;
    let path = dir.join("latency.png");
    render(&path, (1600, 800), title, |area| draw_latency(area, &lines))?;
    Ok(path)
}

/// One metric over the combinations of two settings, for [`write_heatmap`].
pub struct HeatMap<'a> {
    /// The setting along x (columns), e.g. `controller.k`, and its values as written.
    pub x_label: &'a str,
    pub x_values: &'a [String],
    /// The setting along y (rows).
    pub y_label: &'a str,
    pub y_values: &'a [String],
    /// Row-major, `values[row * x_values.len() + column]`; None where a run has no value
    /// (it diverged): drawn grey.
    pub values: &'a [Option<f64>],
    /// What the colour shows, with its unit, e.g. `rms, 2nd half (m)`.
    pub metric: &'a str,
}

/// Writes the heat map as a PNG at `path` (its directory must exist) and returns the path.
/// The colour scale is logarithmic when every value is positive (metrics that span decades),
/// linear otherwise; low values are dark.
pub fn write_heatmap(map: &HeatMap<'_>, title: &str, path: &Path) -> Result<PathBuf, PlotError> {
    let (columns, rows) = (map.x_values.len(), map.y_values.len());
    if map.values.len() != columns * rows || columns == 0 || rows == 0 {
        return Err(PlotError::HeatMapShape {
            columns,
            rows,
            got: map.values.len(),
        });
    }
    ensure_font()?;
    let width = (300 + 160 * columns as u32).max(900);
    let height = (260 + 90 * rows as u32).max(600);
    render(path, (width, height), title, |area| draw_heatmap(area, map))?;
    Ok(path.to_owned())
}

fn create_dir(dir: &Path) -> Result<(), PlotError> {
    fs::create_dir_all(dir).map_err(|source| PlotError::Io {
        path: dir.to_owned(),
        source,
    })
}

// ---------------------------------------------------------------------------------------------
// Font

const FONT: &str = "sans-serif";
const FONT_FILE: &str = "assets/DejaVuSans.ttf";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the bundled font once per process: with the `ab_glyph` feature plotters has no
/// fonts of its own, and every text draw looks the family up in its global table.
fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

// ---------------------------------------------------------------------------------------------
// What is plotted

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Space {
    Task,
    Joint,
}

impl Space {
    fn parse(s: &str) -> Result<Self, PlotError> {
        match s {
            "task" => Ok(Space::Task),
            "joint" => Ok(Space::Joint),
            _ => Err(PlotError::UnknownSpace(s.to_owned())),
        }
    }

    /// Name of axis `i` (0-based) of the space: x₁, x₂ or q₁, q₂, ...
    fn axis(self, i: usize) -> String {
        let stem = match self {
            Space::Task => "x",
            Space::Joint => "q",
        };
        format!("{stem}{}", subscript(i + 1))
    }

    fn unit(self) -> &'static str {
        match self {
            Space::Task => "m",
            Space::Joint => "rad",
        }
    }

    /// Units of M, C and G in the space: they map accelerations and velocities to forces
    /// (task space) or torques (joint space).
    fn model_units(self) -> [&'static str; 3] {
        match self {
            Space::Task => ["kg", "kg/s", "N"],
            Space::Joint => ["kg m²", "kg m²/s", "N m"],
        }
    }
}

/// `n` in Unicode subscript digits, as the paper writes indices.
fn subscript(n: usize) -> String {
    n.to_string()
        .chars()
        .map(|d| char::from_u32(0x2080 + d.to_digit(10).unwrap_or(0)).unwrap_or(d))
        .collect()
}

/// One line of a chart, already reduced for drawing.
struct Line {
    label: String,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// The trace's time column and the space, shared by every figure.
struct Data<'a> {
    trace: &'a Trace,
    space: Space,
    t: Vec<f64>,
}

impl<'a> Data<'a> {
    fn new(trace: &'a Trace, space: Space) -> Self {
        let t = trace.series(Field::T, 0).collect();
        Self { trace, space, t }
    }

    fn time_range(&self) -> Range<f64> {
        let (first, last) = (self.t[0], self.t[self.t.len() - 1]);
        if last > first {
            first..last
        } else {
            first - 0.5..first + 0.5
        }
    }

    /// Component `i` of `field` over time.
    fn line(&self, field: Field, i: usize, label: String, color: RGBColor, dashed: bool) -> Line {
        let y: Vec<f64> = self.trace.series(field, i).collect();
        Line {
            label,
            color,
            dashed,
            points: decimate(&self.t, &y, MAX_POINTS),
        }
    }

    /// Components `0..count` of `field` over time, solid, one colour each.
    fn component_lines(
        &self,
        field: Field,
        count: usize,
        name: impl Fn(usize) -> String,
    ) -> Vec<Line> {
        (0..count)
            .map(|i| self.line(field, i, name(i), palette(i), false))
            .collect()
    }

    /// The Frobenius norm of the matrix or vector `field` over time.
    fn norm_line(&self, field: Field, label: String, color: RGBColor, dashed: bool) -> Line {
        let y: Vec<f64> = (0..self.trace.rows())
            .map(|row| frobenius(self.trace.get(row, field)))
            .collect();
        Line {
            label,
            color,
            dashed,
            points: decimate(&self.t, &y, MAX_POINTS),
        }
    }

    /// Actual (solid) and reference (dashed) lines for each axis of the space.
    fn tracking_lines(
        &self,
        actual: Field,
        reference: Field,
        name: impl Fn(usize) -> String,
    ) -> Vec<Line> {
        let mut lines = Vec::with_capacity(2 * self.trace.dim());
        for i in 0..self.trace.dim() {
            let color = palette(i);
            lines.push(self.line(actual, i, name(i), color, false));
            lines.push(self.line(reference, i, format!("{} ref", name(i)), color, true));
        }
        lines
    }

    /// The end-effector path, component 0 against component 1 of `field`.
    fn path_line(&self, field: Field, label: &str, color: RGBColor, dashed: bool) -> Line {
        let x: Vec<f64> = self.trace.series(field, 0).collect();
        let y: Vec<f64> = self.trace.series(field, 1).collect();
        Line {
            label: label.to_owned(),
            color,
            dashed,
            points: thin(&x, &y, MAX_POINTS),
        }
    }
}

/// Frobenius norm of a row-major matrix (Euclidean norm of a vector).
fn frobenius(entries: &[f64]) -> f64 {
    entries.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Colour of axis or joint `i` (matplotlib's tab10, readable on white).
fn palette(i: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TAB10[i % TAB10.len()];
    RGBColor(r, g, b)
}

// ---------------------------------------------------------------------------------------------
// Reducing long series

/// Reduces a time series to at most `max_points` points: per bucket of consecutive samples it
/// keeps the minimum and the maximum in time order, so the drawn envelope (and any spike) is
/// the same as the full series'. Non-finite samples are dropped, since plotters cannot map them.
fn decimate(t: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let finite = |&(t, y): &(f64, f64)| t.is_finite() && y.is_finite();
    let points = t.iter().copied().zip(y.iter().copied());
    if t.len() <= max_points {
        return points.filter(finite).collect();
    }
    let buckets = (max_points / 2).max(1);
    let size = t.len().div_ceil(buckets);
    let all: Vec<(f64, f64)> = points.collect();
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in all.chunks(size) {
        let mut kept = chunk.iter().copied().filter(finite);
        let Some(first) = kept.next() else { continue };
        let (mut lo, mut hi) = ((0, first), (0, first));
        for (k, p) in kept.enumerate() {
            if p.1 < lo.1.1 {
                lo = (k + 1, p);
            }
            if p.1 > hi.1.1 {
                hi = (k + 1, p);
            }
        }
        let (a, b) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
        out.push(a.1);
        if b.0 != a.0 {
            out.push(b.1);
        }
    }
    out
}

/// Reduces a path (not a function of its x) to at most about `max_points` points by keeping
/// every k-th sample and the last one; min/max buckets would scramble a path's order.
fn thin(x: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let step = x.len().div_ceil(max_points.max(1)).max(1);
    let last = x.len().saturating_sub(1);
    x.iter()
        .zip(y)
        .enumerate()
        .filter(|&(k, _)| k % step == 0 || k == last)
        .map(|(_, (&x, &y))| (x, y))
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect()
}

/// The drawable lines of the latency figure, in (1/(1 − p), µs); colours follow the curves'
/// positions, skipped ones included, so a quantity keeps its colour from run to run.
fn latency_lines(curves: &[LatencyCurve<'_>]) -> Vec<Line> {
    curves
        .iter()
        .enumerate()
        .filter_map(|(i, curve)| {
            let points: Vec<(f64, f64)> = curve
                .points
                .iter()
                .filter(|(p, _)| p.is_finite())
                .map(|&(p, ns)| (percentile_axis(p), latency_us(ns)))
                .collect();
            (!points.is_empty()).then(|| Line {
                label: curve.name.to_owned(),
                color: palette(i),
                dashed: false,
                points,
            })
        })
        .collect()
}

/// HdrHistogram's percentile axis, 1/(1 − p): 0% → 1, 90% → 10, 99% → 100, ... Clamped at
/// [`LATENCY_MAX_PERCENTILE`] because 100% maps to infinity.
fn percentile_axis(percentile: f64) -> f64 {
    let p = percentile.clamp(0.0, LATENCY_MAX_PERCENTILE) / 100.0;
    1.0 / (1.0 - p)
}

/// Nanoseconds to µs, raised to [`LATENCY_FLOOR_US`] since log(0) cannot be drawn.
fn latency_us(ns: u64) -> f64 {
    (ns as f64 / 1000.0).max(LATENCY_FLOOR_US)
}

// ---------------------------------------------------------------------------------------------
// Axis ranges

/// Range of the given values with 5 % padding; a constant or empty series gets a unit-ish
/// range around its value so the chart still has an extent.
fn padded_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return -1.0..1.0;
    }
    let span = hi - lo;
    if span <= 1e-12 * lo.abs().max(hi.abs()) {
        let half = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        return lo - half..hi + half;
    }
    lo - 0.05 * span..hi + 0.05 * span
}

/// Extends a range upwards so that a legend in an upper corner, `entries` lines tall (0 for
/// none), sits above the data instead of over it.
fn with_legend_room(y: Range<f64>, entries: usize, plot_height: f64) -> Range<f64> {
    if entries == 0 || plot_height <= 0.0 {
        return y;
    }
    let legend_px = (entries as f64) * LEGEND_ROW_PX + 2.0 * LEGEND_MARGIN_PX;
    let fraction = (legend_px / plot_height).min(0.5);
    y.start..y.start + (y.end - y.start) / (1.0 - fraction)
}

/// [`with_legend_room`] for a log axis: the room is the same fraction of the height, which on
/// a log axis is a fraction of the decades spanned.
fn with_log_legend_room(y: Range<f64>, entries: usize, plot_height: f64) -> Range<f64> {
    let decades = with_legend_room(y.start.log10()..y.end.log10(), entries, plot_height);
    10f64.powf(decades.start)..10f64.powf(decades.end)
}

/// Rows of the legend [`draw_lines`] draws: one per line, or 0 since a single line gets none.
fn legend_entries(lines: &[Line]) -> usize {
    if lines.len() > 1 { lines.len() } else { 0 }
}

/// Widens one of the ranges so a unit spans the same number of pixels on both axes.
fn equal_scale(x: Range<f64>, y: Range<f64>, (w, h): (f64, f64)) -> (Range<f64>, Range<f64>) {
    let per_px = ((x.end - x.start) / w).max((y.end - y.start) / h);
    let around = |r: Range<f64>, px: f64| {
        let (mid, half) = (0.5 * (r.start + r.end), 0.5 * per_px * px);
        mid - half..mid + half
    };
    (around(x, w), around(y, h))
}

/// Range for a log axis: whole decades around the data (raised to `floor`), at least one
/// decade, so the axis always has labelled ticks (plotters labels powers of ten).
fn log_range(values: impl Iterator<Item = f64>, floor: f64) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return floor..10.0 * floor;
    }
    // A value a rounding error past a decade (1/(1 − 0.99999) is 100000.0000008) does not
    // open a new, empty decade.
    const SLACK: f64 = 1e-9;
    let lo = (lo.max(floor).log10() + SLACK).floor();
    let hi = (hi.max(floor).log10() - SLACK).ceil().max(lo + 1.0);
    // A hair wider than the decades, so rounding in plotters' tick search keeps both ends.
    0.999 * 10f64.powf(lo)..1.001 * 10f64.powf(hi)
}

// ---------------------------------------------------------------------------------------------
// Drawing

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), Box<dyn Error + Send + Sync>>;
type Figure = fn(&Area<'_>, &Data<'_>) -> DrawResult;

const TITLE_SIZE: u32 = 30;
const CAPTION_SIZE: u32 = 22;
const DESC_SIZE: u32 = 18;
const LABEL_SIZE: u32 = 15;
const LEGEND_SIZE: u32 = 16;
/// Legend geometry as plotters lays it out for LEGEND_SIZE text (approximate, for headroom).
const LEGEND_ROW_PX: f64 = 22.0;
const LEGEND_MARGIN_PX: f64 = 14.0;
/// Space around a chart and for its tick labels and axis descriptions.
const MARGIN: u32 = 14;
const TOP_MARGIN: u32 = 8;
const X_LABEL_AREA: u32 = 55;
const Y_LABEL_AREA: u32 = 80;
/// Right margin of the latency chart: its last x tick label is centred on the right edge and
/// needs about half its width past it.
const LATENCY_RIGHT_MARGIN: u32 = 55;

/// Draws one figure into the PNG at `path`: white background, `title` on top, then `draw`.
fn render(
    path: &Path,
    size: (u32, u32),
    title: &str,
    draw: impl FnOnce(&Area<'_>) -> DrawResult,
) -> Result<(), PlotError> {
    // The bitmap backend writes the file only at the end and reports I/O failures as a debug
    // dump; creating it first gives a clear message for the usual failures.
    File::create(path).map_err(|source| PlotError::Io {
        path: path.to_owned(),
        source,
    })?;
    let result = (|| -> DrawResult {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE)?;
        // Some room above the title: glyphs are placed a little high with ab_glyph.
        let body = root
            .margin(TOP_MARGIN, 0, 0, 0)
            .titled(title, (FONT, TITLE_SIZE))?;
        draw(&body)?;
        root.present()?;
        Ok(())
    })();
    result.map_err(|err| {
        // Do not leave a blank or partial image that looks like a result.
        let _ = fs::remove_file(path);
        PlotError::Draw {
            path: path.to_owned(),
            reason: err.to_string(),
        }
    })
}

/// Draws a panel's caption; returns the area left for the chart and the size in pixels of its
/// plotting area (known up front because margins and label areas are fixed).
fn panel<'a>(
    area: &Area<'a>,
    caption: &str,
) -> Result<(Area<'a>, (f64, f64)), Box<dyn Error + Send + Sync>> {
    let body = area.titled(caption, (FONT, CAPTION_SIZE))?;
    let (w, h) = body.dim_in_pixel();
    let plot_w = w.saturating_sub(2 * MARGIN + Y_LABEL_AREA).max(1);
    let plot_h = h.saturating_sub(2 * MARGIN + X_LABEL_AREA).max(1);
    Ok((body, (f64::from(plot_w), f64::from(plot_h))))
}

fn builder<'a, 'b>(body: &'a Area<'b>) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut builder = ChartBuilder::on(body);
    builder
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    builder
}

/// A chart with linear axes on a panel's `body` (see [`panel`]).
fn draw_chart(
    body: &Area<'_>,
    (x_desc, y_desc): (&str, &str),
    x: Range<f64>,
    y: Range<f64>,
    lines: &[Line],
) -> DrawResult {
    let (x_span, y_span) = (x.end - x.start, y.end - y.start);
    let mut chart = builder(body).build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&|v| tick_label(*v, x_span))
        .y_label_formatter(&|v| tick_label(*v, y_span))
        .label_style((FONT, LABEL_SIZE))
        .axis_desc_style((FONT, DESC_SIZE))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(BLACK.mix(0.05))
        .draw()?;
    draw_lines(&mut chart, lines)
}

/// A panel of `lines` over time with a linear y axis fitted to them plus legend room.
fn draw_time_chart(
    area: &Area<'_>,
    caption: &str,
    y_desc: &str,
    t: Range<f64>,
    lines: &[Line],
) -> DrawResult {
    let (body, (_, plot_h)) = panel(area, caption)?;
    let y = padded_range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
    let y = with_legend_room(y, legend_entries(lines), plot_h);
    draw_chart(&body, ("t (s)", y_desc), t, y, lines)
}

/// A linear axis' tick label as plotters writes it, except that a tick a rounding error away
/// from zero (e.g. -1e-17) reads "0.0", not "-0.0".
fn tick_label(value: f64, span: f64) -> String {
    let value = if value.abs() < 1e-9 * span {
        0.0
    } else {
        value
    };
    FloatPrettyPrinter {
        allow_scientific: false,
        min_decimal: 1,
        max_decimal: 5,
    }
    .print(value)
}

/// Draws the lines and, when there is more than one, their legend.
fn draw_lines<'a, 'b: 'a, CT>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    lines: &[Line],
) -> DrawResult
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    draw_series(chart, lines)?;
    if legend_entries(lines) > 0 {
        draw_legend(chart, SeriesLabelPosition::UpperRight)?;
    }
    Ok(())
}

/// Draws the lines, each with its legend entry (drawn later by [`draw_legend`]).
fn draw_series<'a, 'b: 'a, CT>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    lines: &[Line],
) -> DrawResult
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    for line in lines {
        let style = line.color.stroke_width(2);
        let points = line.points.iter().copied();
        if line.dashed {
            chart
                .draw_series(DashedLineSeries::new(points, 10, 6, style))?
                .label(line.label.as_str())
                .legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 4, style)
                });
        } else {
            chart
                .draw_series(LineSeries::new(points, style))?
                .label(line.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
        }
    }
    Ok(())
}

fn draw_legend<'a, 'b: 'a, CT>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    position: SeriesLabelPosition,
) -> DrawResult
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, LEGEND_SIZE))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The figures

/// Figure 4 of the paper: positions, velocities, torques and the path (or the error).
fn draw_tracking(area: &Area<'_>, data: &Data<'_>) -> DrawResult {
    let panels = area.split_evenly((2, 2));
    let (space, unit, t) = (data.space, data.space.unit(), data.time_range());
    let index = |stem: &'static str| move |i: usize| format!("{stem}{}", subscript(i + 1));

    let charts = [
        (
            "(a) Position",
            format!("position ({unit})"),
            data.tracking_lines(Field::Pos, Field::Ref, |i| space.axis(i)),
        ),
        (
            "(b) Velocity",
            format!("velocity ({unit}/s)"),
            data.tracking_lines(Field::Vel, Field::RefVel, |i| {
                format!("d{}/dt", space.axis(i))
            }),
        ),
        (
            "(c) Joint torques",
            "torque (N m)".to_owned(),
            data.component_lines(Field::Tau, data.trace.joints(), index("τ")),
        ),
    ];
    for ((caption, y_desc, lines), panel) in charts.iter().zip(&panels) {
        draw_time_chart(panel, caption, y_desc, t.clone(), lines)?;
    }

    match space {
        Space::Task => draw_path(&panels[3], data),
        Space::Joint => {
            let errors = data.component_lines(Field::E, data.trace.dim(), index("e"));
            let y_desc = format!("error ({unit})");
            draw_time_chart(&panels[3], "(d) Tracking error", &y_desc, t, &errors)
        }
    }
}

/// Panel (d) in task space: the end-effector path in the plane, equally scaled.
fn draw_path(area: &Area<'_>, data: &Data<'_>) -> DrawResult {
    let lines = [
        data.path_line(Field::Pos, "actual", palette(0), false),
        data.path_line(Field::Ref, "reference", palette(3), true),
    ];
    let (body, plot) = panel(area, "(d) End-effector path")?;
    let x = padded_range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)));
    let y = padded_range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
    let y = with_legend_room(y, legend_entries(&lines), plot.1);
    let (x, y) = equal_scale(x, y, plot);
    draw_chart(&body, ("x₁ (m)", "x₂ (m)"), x, y, &lines)
}

/// The tracking error norm on a log axis.
fn draw_error(area: &Area<'_>, data: &Data<'_>) -> DrawResult {
    let unit = data.space.unit();
    let mut line = data.line(Field::ENorm, 0, "‖e‖".to_owned(), palette(0), false);
    // log(0) is -inf: raise exact tracking and round-off noise to a visible floor.
    for p in &mut line.points {
        p.1 = p.1.max(ERROR_FLOOR);
    }
    let y = log_range(line.points.iter().map(|p| p.1), ERROR_FLOOR);

    let caption = format!(
        "Tracking error norm ‖e‖ (log scale; values below {ERROR_FLOOR:.0e} shown at {ERROR_FLOOR:.0e})"
    );
    let (body, _) = panel(area, &caption)?;
    let mut chart = builder(&body).build_cartesian_2d(data.time_range(), y.log_scale())?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(format!("‖e‖ ({unit})"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, LABEL_SIZE))
        .axis_desc_style((FONT, DESC_SIZE))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(BLACK.mix(0.05))
        .draw()?;
    draw_lines(&mut chart, std::slice::from_ref(&line))
}

/// The Frobenius norms of the estimated against the true M, C and G, one panel each.
fn draw_estimates(area: &Area<'_>, data: &Data<'_>) -> DrawResult {
    let terms = [
        (
            "(a) Inertia M: Frobenius norm",
            "M",
            Field::MHat,
            Field::MTrue,
        ),
        (
            "(b) Coriolis/centripetal C: Frobenius norm",
            "C",
            Field::CHat,
            Field::CTrue,
        ),
        (
            "(c) Gravity G: Euclidean norm",
            "G",
            Field::GHat,
            Field::GTrue,
        ),
    ];
    let panels = area.split_evenly((terms.len(), 1));
    let units = data.space.model_units();
    for (((caption, name, hat, truth), panel), unit) in terms.into_iter().zip(&panels).zip(units) {
        let lines = [
            data.norm_line(hat, format!("{name} estimate"), palette(0), false),
            data.norm_line(truth, format!("{name} true"), palette(3), true),
        ];
        let y_desc = format!("‖{name}‖ ({unit})");
        draw_time_chart(panel, caption, &y_desc, data.time_range(), &lines)?;
    }
    Ok(())
}

/// The colour of a value's position `f` in 0..=1 on viridis (dark purple low, yellow high),
/// interpolated between five of its stops.
fn viridis(f: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let x = f.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let t = x - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * t).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Maps values to 0..=1 for the colour scale: log when all are positive, else linear.
struct ColourScale {
    log: bool,
    lo: f64,
    hi: f64,
}

impl ColourScale {
    fn new(values: impl Iterator<Item = f64> + Clone) -> Self {
        let finite = values.filter(|v| v.is_finite());
        let log = finite.clone().all(|v| v > 0.0);
        let map = |v: f64| if log { v.log10() } else { v };
        let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(map(v)), hi.max(map(v)))
        });
        let (lo, hi) = if lo > hi { (0.0, 1.0) } else { (lo, hi) };
        Self { log, lo, hi }
    }

    fn position(&self, v: f64) -> f64 {
        let v = if self.log { v.log10() } else { v };
        if self.hi > self.lo {
            (v - self.lo) / (self.hi - self.lo)
        } else {
            0.5
        }
    }

    fn value_at(&self, f: f64) -> f64 {
        let v = self.lo + f * (self.hi - self.lo);
        if self.log { 10f64.powf(v) } else { v }
    }
}

/// The heat map: a grid of coloured, labelled cells, and a colour bar on the right.
fn draw_heatmap(area: &Area<'_>, map: &HeatMap<'_>) -> DrawResult {
    let (columns, rows) = (map.x_values.len(), map.y_values.len());
    let scale = ColourScale::new(map.values.iter().flatten().copied());
    let (w, _) = area.dim_in_pixel();
    let (grid_area, bar_area) = area.split_horizontally(w.saturating_sub(190));

    let label = |values: &[String], v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) => values.get(*i).cloned().unwrap_or_default(),
        _ => String::new(),
    };
    // A segmented 0..n - 1 has one segment per value (plotters' integer ranges include their
    // end).
    let mut chart = builder(&grid_area).build_cartesian_2d(
        (0..columns - 1).into_segmented(),
        (0..rows - 1).into_segmented(),
    )?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(columns)
        .y_labels(rows)
        .x_desc(map.x_label)
        .y_desc(map.y_label)
        .x_label_formatter(&|v| label(map.x_values, v))
        .y_label_formatter(&|v| label(map.y_values, v))
        .label_style((FONT, LABEL_SIZE + 2))
        .axis_desc_style((FONT, DESC_SIZE))
        .draw()?;
    let centred =
        TextStyle::from((FONT, LEGEND_SIZE).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    for row in 0..rows {
        for column in 0..columns {
            let value = map.values[row * columns + column].filter(|v| v.is_finite());
            let (fill, text) = match value {
                Some(v) => (viridis(scale.position(v)), format!("{v:.3e}")),
                None => (RGBColor(190, 190, 190), "diverged".to_owned()),
            };
            let corner = |c: usize, r: usize| (SegmentValue::Exact(c), SegmentValue::Exact(r));
            chart.draw_series(std::iter::once(Rectangle::new(
                [corner(column, row), corner(column + 1, row + 1)],
                fill.filled(),
            )))?;
            // Dark text on the light end of the scale and on grey, white on the dark end.
            let light = value.is_none_or(|v| scale.position(v) > 0.6);
            let style = centred.color(if light { &BLACK } else { &WHITE });
            chart.draw_series(std::iter::once(Text::new(
                text,
                (SegmentValue::CenterOf(column), SegmentValue::CenterOf(row)),
                style,
            )))?;
        }
    }

    // The colour bar: 100 bands from low to high, labelled at five values.
    let bands = 100;
    let mut bar = ChartBuilder::on(&bar_area)
        .margin(MARGIN)
        .margin_right(20)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(90)
        .caption(map.metric, (FONT, LABEL_SIZE))
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|f| format!("{:.2e}", scale.value_at(*f)))
        .label_style((FONT, LABEL_SIZE))
        .draw()?;
    bar.draw_series((0..bands).map(|i| {
        let (f0, f1) = (i as f64 / bands as f64, (i + 1) as f64 / bands as f64);
        Rectangle::new([(0.0, f0), (1.0, f1)], viridis(0.5 * (f0 + f1)).filled())
    }))?;
    Ok(())
}

/// The latency figure: percentile distributions on HdrHistogram's axes. The legend goes upper
/// left, where the curves are lowest (the tails rise to the right), in room kept above them.
fn draw_latency(area: &Area<'_>, lines: &[Line]) -> DrawResult {
    let (body, (_, plot_h)) = panel(area, "Loop timing: percentile distribution")?;
    let points = || lines.iter().flat_map(|l| l.points.iter().copied());
    let x = log_range(points().map(|p| p.0), 1.0);
    let y = log_range(points().map(|p| p.1), LATENCY_FLOOR_US);
    let y = with_log_legend_room(y, lines.len(), plot_h);
    // Left to itself plotters also labels 2, 3, ... times the decades on short log axes;
    // fixed ticks put the x labels exactly on 90%, 99%, ... and give y a 1-2-5 sequence.
    let (x_bold, _) = log_ticks(&x, false);
    let (y_bold, y_light) = log_ticks(&y, true);
    let x = x.log_scale().with_key_points(x_bold);
    let y = y
        .log_scale()
        .with_key_points(y_bold)
        .with_light_points(y_light);

    // The last tick sits on the right edge; its label ("99.9999%") needs room past it.
    let mut chart = builder(&body)
        .margin_right(LATENCY_RIGHT_MARGIN)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc("percentile (log scale of 1/(1 − p))")
        .y_desc("latency (µs)")
        .x_label_formatter(&|v| percentile_label(*v))
        .y_label_formatter(&|v| latency_label(*v))
        .label_style((FONT, LABEL_SIZE))
        .axis_desc_style((FONT, DESC_SIZE))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(BLACK.mix(0.05))
        .draw()?;
    draw_series(&mut chart, lines)?;
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)
}

/// Ticks of a log axis over `range`: labelled (bold) ones at the powers of ten, and with
/// `dense` also at 2 and 5 times them when the axis spans about 3 decades or fewer (else it
/// would have only 2 to 4 labels); light grid lines at the other multiples (with `dense` only).
fn log_ticks(range: &Range<f64>, dense: bool) -> (Vec<f64>, Vec<f64>) {
    let (lo, hi) = (range.start.log10().floor(), range.end.log10().ceil());
    let labelled: &[f64] = if dense && (range.end / range.start).log10() < 3.5 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0]
    };
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    for decade in (lo as i32)..=(hi as i32) {
        for m in 1..10 {
            let m = f64::from(m);
            let v = m * 10f64.powi(decade);
            if !range.contains(&v) {
                continue;
            }
            if labelled.contains(&m) {
                bold.push(v);
            } else if dense {
                light.push(v);
            }
        }
    }
    (bold, light)
}

/// The percentile at `x` = 1/(1 − p) as HdrHistogram labels it: 0%, 90%, 99%, 99.9%, ...
/// with as many decimals as the decade needs.
fn percentile_label(x: f64) -> String {
    let percentile = 100.0 * (1.0 - 1.0 / x);
    let decimals = (x.log10().round() - 2.0).max(0.0) as usize;
    format!("{percentile:.decimals$}%")
}

/// A latency tick in µs, plain rather than in exponent notation, with just the decimals a
/// tick below 1 µs needs: 0.005, 0.1, 2, 1000.
fn latency_label(us: f64) -> String {
    let decimals = (-(us.log10() + 1e-9).floor()).max(0.0) as usize;
    format!("{us:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimate_keeps_spikes_and_order() {
        let t: Vec<f64> = (0..10_000).map(f64::from).collect();
        let mut y = vec![0.0; t.len()];
        y[1234] = 5.0;
        y[7777] = -3.0;
        let points = decimate(&t, &y, 100);
        assert!(points.len() <= 100);
        assert!(points.contains(&(1234.0, 5.0)) && points.contains(&(7777.0, -3.0)));
        assert!(points.windows(2).all(|w| w[0].0 < w[1].0), "time order");
    }

    #[test]
    fn short_series_are_kept_but_non_finite_dropped() {
        let points = decimate(&[0.0, 1.0, 2.0], &[1.0, f64::NAN, 3.0], 100);
        assert_eq!(points, [(0.0, 1.0), (2.0, 3.0)]);
    }

    #[test]
    fn thin_keeps_the_ends() {
        let x: Vec<f64> = (0..10_001).map(f64::from).collect();
        let points = thin(&x, &x, 4000);
        assert!(points.len() <= 4001);
        assert_eq!(points.first(), Some(&(0.0, 0.0)));
        assert_eq!(points.last(), Some(&(10_000.0, 10_000.0)));
    }

    #[test]
    fn log_range_spans_whole_decades() {
        let r = log_range(
            [0.0, 3e-4, 0.02]
                .into_iter()
                .map(|v: f64| v.max(ERROR_FLOOR)),
            ERROR_FLOOR,
        );
        assert!(
            (r.start / 1e-12 - 1.0).abs() < 0.01 && (r.end / 0.1 - 1.0).abs() < 0.01,
            "{r:?}"
        );
        let r = log_range([0.5, 0.5].into_iter(), ERROR_FLOOR);
        assert!(r.end / r.start > 9.0, "{r:?}");
        // Rounding a hair past a decade does not add one.
        let r = log_range([1.0, percentile_axis(99.999)].into_iter(), 1.0);
        assert!((r.end / 1e5 - 1.0).abs() < 0.01, "{r:?}");
    }

    #[test]
    fn percentile_axis_and_labels() {
        let ticks = [0.0, 90.0, 99.0, 99.9, 99.99, 99.999];
        let labels: Vec<String> = ticks
            .iter()
            .map(|&p| percentile_label(percentile_axis(p)))
            .collect();
        assert_eq!(labels, ["0%", "90%", "99%", "99.9%", "99.99%", "99.999%"]);
        assert!(
            (percentile_axis(100.0) / 1e6 - 1.0).abs() < 1e-6,
            "100% drawn at 99.9999%"
        );
        assert_eq!(percentile_axis(-1.0), 1.0);
    }

    #[test]
    fn latency_labels_and_floor() {
        let labels: Vec<String> = [0.001, 0.005, 0.1, 2.0, 1000.0]
            .into_iter()
            .map(latency_label)
            .collect();
        assert_eq!(labels, ["0.001", "0.005", "0.1", "2", "1000"]);
        assert_eq!(latency_us(0), LATENCY_FLOOR_US);
        assert_eq!(latency_us(2500), 2.5);
    }

    #[test]
    fn log_ticks_label_decades_and_more_when_few() {
        let (bold, light) = log_ticks(&(0.999..1001.0), true);
        assert_eq!(
            bold,
            [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0]
        );
        assert_eq!(light.len(), 3 * 6);
        let (bold, light) = log_ticks(&(0.999..1.001e6), false);
        assert_eq!(bold, [1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6]);
        assert!(light.is_empty());
    }

    #[test]
    fn heat_map_colours_run_dark_to_light_on_a_log_scale() {
        let scale = ColourScale::new([1e-6, 1e-4, 1e-2].into_iter());
        assert!(scale.log);
        assert!(
            (scale.position(1e-4) - 0.5).abs() < 1e-12,
            "a decade is a decade"
        );
        assert!((scale.value_at(1.0) / 1e-2 - 1.0).abs() < 1e-12);
        let linear = ColourScale::new([-1.0, 0.0, 3.0].into_iter());
        assert!(!linear.log && linear.position(0.0) == 0.25);
        let brightness = |c: RGBColor| u32::from(c.0) + u32::from(c.1) + u32::from(c.2);
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        assert!(brightness(viridis(0.2)) < brightness(viridis(0.8)));
    }

    #[test]
    fn equal_scale_gives_same_units_per_pixel() {
        let (x, y) = equal_scale(0.0..1.0, 0.0..4.0, (800.0, 400.0));
        assert!(((x.end - x.start) / 800.0 - (y.end - y.start) / 400.0).abs() < 1e-12);
        assert!(x.start <= 0.0 && x.end >= 1.0 && y.start <= 0.0 && y.end >= 4.0);
    }
}
