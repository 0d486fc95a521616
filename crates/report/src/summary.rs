//! summary.json: the one machine-readable result of a run (fields as in DESIGN.md).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::metrics::{ModelErrorMetrics, TorqueMetrics, TrackingMetrics};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub cell: String,
    /// "offline", "lockstep" or "realtime".
    pub mode: String,
    pub rate_hz: f64,
    /// null for a run until stopped.
    pub duration_s: Option<f64>,
    pub cycles: u64,
    pub controller: String,
    pub tracking: TrackingMetrics,
    pub torque: TorqueMetrics,
    /// How far the controller's M, C, G were from the plant's over the second half (for a
    /// `nerve run` longer than two minutes or until stopped: over its last minute, the time
    /// series' window); null when the run stopped before it or when the run's mode does not
    /// measure it.
    pub model_error: Option<ModelErrorMetrics>,
    /// Timing histograms by name (absent offline, where there is no clock to measure).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing: Option<BTreeMap<String, TimingSummary>>,
    /// Missing or late torques (realtime and lockstep).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_misses: Option<u64>,
    /// Overruns of the plant's own clock: it woke more than a period late (realtime).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overruns: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<SampleCounts>,
    /// The plant adapter's health as its last state reported it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant_health: Option<PlantHealth>,
    pub safe_stop: Option<SafeStop>,
    /// How the run ended: when its end began (its duration, a signal) and when the arm was
    /// found at rest (null: not within `plant.end_timeout_s`, or a safe stop took over).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<RunEndSummary>,
    /// Why the run ended before its duration, if it did for a reason other than a safe stop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunEndSummary {
    pub began_s: f64,
    pub at_rest_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingSummary {
    pub count: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleCounts {
    pub state: StreamCounts,
    pub torque: StreamCounts,
    pub telemetry: StreamCounts,
}

/// One stream at the supervisor: `published` is the publisher's own count (carried in each
/// sample), so `lost` includes samples dropped before they reached the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamCounts {
    pub published: u64,
    pub received: u64,
    pub lost: u64,
    /// Samples dropped for not fitting the cell (another joint count).
    pub rejected: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantHealth {
    /// "ok", "degraded" or "faulted".
    pub status: String,
    pub incomplete_measurements: u64,
    pub transport_errors: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafeStop {
    pub reason: String,
    pub seq: u64,
    pub t_s: f64,
    pub detail: String,
}

impl Summary {
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("summary serialises")
    }

    /// Reads a summary.json back (what `nerve run` prints from).
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }
}
