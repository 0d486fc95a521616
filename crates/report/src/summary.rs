//! summary.json: the one machine-readable result of a run (fields as in DESIGN.md).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::metrics::{ModelErrorMetrics, TorqueMetrics, TrackingMetrics};

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub cell: String,
    /// "offline", "lockstep" or "realtime".
    pub mode: String,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub cycles: u64,
    pub controller: String,
    pub tracking: TrackingMetrics,
    pub torque: TorqueMetrics,
    /// How far the controller's M, C, G were from the plant's over the second half; null when
    /// the run stopped before it or when the run's mode does not measure it.
    pub model_error: Option<ModelErrorMetrics>,
    /// Timing histograms by name (absent offline, where there is no clock to measure).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<BTreeMap<String, TimingSummary>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deadline_misses: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples: Option<SampleCounts>,
    pub safe_stop: Option<SafeStop>,
    /// Why the run ended before its duration, if it did for a reason other than a safe stop.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimingSummary {
    pub count: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleCounts {
    pub published: u64,
    pub received: u64,
    pub lost: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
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
}
