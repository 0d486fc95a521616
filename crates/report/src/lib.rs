//! What a run leaves behind: metrics, summary.json, the time series and plots.
//!
//! - [`Trace`]: the per-tick time series (preallocated, appendable inside a loop), written as
//!   CSV (`timeseries.csv`);
//! - [`metrics`]: tracking and torque metrics with shared/MODEL.md's definitions, the same for
//!   offline, lockstep and realtime runs;
//! - [`Summary`], summary.json, and [`PlantStatus`], the plant's plant-status.json;
//! - [`plots`]: PNG figures like the paper's figure 4 plus the tracking error on a log scale,
//!   drawn with plotters and a bundled font, so no system font libraries are needed.

pub mod metrics;
mod plant_status;
pub mod plots;
pub mod recording;
mod run_dir;
mod summary;
mod trace;

pub use plant_status::{
    BrakeReport, EndReport, HealthReport, PlantStatus, StatusBitsReport, SyncAnswerReport,
};
pub use run_dir::{create_run_dir, remove_previous_run, write_json};
pub use summary::{
    PlantHealth, RunEndSummary, SafeStop, SampleCounts, StreamCounts, Summary, TimingSummary,
};
pub use trace::{Field, RowMut, Trace};
