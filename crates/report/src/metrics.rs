//! The run metrics of shared/MODEL.md, with one definition for every mode.

use serde::Serialize;

use crate::trace::{Field, Trace};

/// Tracking quality over a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingMetrics {
    /// "task" or "joint": the space e is measured in (m or rad).
    pub space: String,
    /// sqrt(mean e_k^2) over all ticks.
    pub rms: f64,
    /// The same over t_k >= duration / 2.
    pub rms_second_half: f64,
    pub max: f64,
    /// First time after which e_k stays below `settle_tolerance`; None if it never does.
    pub settle_s: Option<f64>,
    pub settle_tolerance: f64,
}

/// Torque extremes and chattering.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TorqueMetrics {
    pub max_nm: Vec<f64>,
    pub min_nm: Vec<f64>,
    /// Mean over ticks and joints of |tau_k - tau_k-1|, N m per tick.
    pub chatter_nm: f64,
}

pub fn tracking(
    trace: &Trace,
    space: &str,
    duration_s: f64,
    settle_tolerance: f64,
) -> TrackingMetrics {
    let (mut sum, mut n, mut sum_half, mut n_half, mut max) = (0.0, 0usize, 0.0, 0usize, 0.0f64);
    let mut settle_s = None;
    for (t, e) in trace.series(Field::T, 0).zip(trace.series(Field::ENorm, 0)) {
        sum += e * e;
        n += 1;
        if t >= 0.5 * duration_s {
            sum_half += e * e;
            n_half += 1;
        }
        max = max.max(e);
        // Settled from the first tick of the final run of ticks below tolerance.
        if e < settle_tolerance {
            settle_s.get_or_insert(t);
        } else {
            settle_s = None;
        }
    }
    let rms = |s: f64, n: usize| if n == 0 { 0.0 } else { (s / n as f64).sqrt() };
    TrackingMetrics {
        space: space.to_owned(),
        rms: rms(sum, n),
        rms_second_half: rms(sum_half, n_half),
        max,
        settle_s,
        settle_tolerance,
    }
}

pub fn torque(trace: &Trace) -> TorqueMetrics {
    let joints = trace.joints();
    let (mut max_nm, mut min_nm) = (vec![f64::NEG_INFINITY; joints], vec![f64::INFINITY; joints]);
    let (mut chatter, mut steps) = (0.0, 0usize);
    for j in 0..joints {
        let mut previous: Option<f64> = None;
        for tau in trace.series(Field::Tau, j) {
            max_nm[j] = max_nm[j].max(tau);
            min_nm[j] = min_nm[j].min(tau);
            if let Some(p) = previous {
                chatter += (tau - p).abs();
                steps += 1;
            }
            previous = Some(tau);
        }
    }
    if trace.rows() == 0 {
        max_nm.fill(0.0);
        min_nm.fill(0.0);
    }
    TorqueMetrics {
        max_nm,
        min_nm,
        chatter_nm: if steps == 0 {
            0.0
        } else {
            chatter / steps as f64
        },
    }
}
