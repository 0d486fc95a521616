//! The run metrics of shared/MODEL.md, with one definition for every mode.

use nerve_model::MAX_JOINTS;
use serde::{Deserialize, Serialize};

use crate::trace::{Field, Trace};

/// Tracking quality over a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackingMetrics {
    /// "task" or "joint": the space e is measured in (m or rad).
    pub space: String,
    /// sqrt(mean e_k^2) over all ticks.
    pub rms: f64,
    /// The same over t_k >= duration / 2; None when the run ended before reaching it.
    pub rms_second_half: Option<f64>,
    pub max: f64,
    /// First time after which e_k stays below `settle_tolerance`; None if it never does.
    pub settle_s: Option<f64>,
    pub settle_tolerance: f64,
}

/// Torque extremes and chattering.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TorqueMetrics {
    pub max_nm: Vec<f64>,
    pub min_nm: Vec<f64>,
    /// Mean over ticks and joints of |tau_k - tau_k-1|, N m per tick.
    pub chatter_nm: f64,
}

/// Streaming form of the metrics: fed one tick at a time (no allocation at all), so the
/// offline runner and the real-time supervisor compute them with the same arithmetic in the
/// same order, and a lockstep run matches its offline twin bit for bit. `Copy`, so a loop
/// can hand a snapshot to another thread for a periodic summary.
#[derive(Debug, Clone, Copy)]
pub struct MetricsAccumulator {
    half_s: f64,
    settle_tolerance: f64,
    sum: f64,
    n: usize,
    sum_half: f64,
    n_half: usize,
    max: f64,
    settle_s: Option<f64>,
    joints: usize,
    max_nm: [f64; MAX_JOINTS],
    min_nm: [f64; MAX_JOINTS],
    previous: [f64; MAX_JOINTS],
    chatter: f64,
    chatter_steps: usize,
}

impl MetricsAccumulator {
    /// For `joints` joints (at most `MAX_JOINTS`) over a run of `duration_s` (infinite for
    /// a run until stopped: no second half).
    pub fn new(joints: usize, duration_s: f64, settle_tolerance: f64) -> Self {
        assert!(
            joints <= MAX_JOINTS,
            "{joints} joints, at most {MAX_JOINTS}"
        );
        Self {
            half_s: 0.5 * duration_s,
            settle_tolerance,
            sum: 0.0,
            n: 0,
            sum_half: 0.0,
            n_half: 0,
            max: 0.0,
            settle_s: None,
            joints,
            max_nm: [f64::NEG_INFINITY; MAX_JOINTS],
            min_nm: [f64::INFINITY; MAX_JOINTS],
            previous: [0.0; MAX_JOINTS],
            chatter: 0.0,
            chatter_steps: 0,
        }
    }

    /// One tick: its time, the error norm and the torque applied from it.
    pub fn push(&mut self, t: f64, e: f64, tau: &[f64]) {
        self.sum += e * e;
        if t >= self.half_s {
            self.sum_half += e * e;
            self.n_half += 1;
        }
        self.max = self.max.max(e);
        // Settled from the first tick of the final run of ticks below tolerance.
        if e < self.settle_tolerance {
            self.settle_s.get_or_insert(t);
        } else {
            self.settle_s = None;
        }
        for (j, &v) in tau.iter().enumerate() {
            self.max_nm[j] = self.max_nm[j].max(v);
            self.min_nm[j] = self.min_nm[j].min(v);
            if self.n > 0 {
                self.chatter += (v - self.previous[j]).abs();
                self.chatter_steps += 1;
            }
            self.previous[j] = v;
        }
        self.n += 1;
    }

    pub fn ticks(&self) -> usize {
        self.n
    }

    pub fn tracking(&self, space: &str) -> TrackingMetrics {
        let rms = |s: f64, n: usize| if n == 0 { 0.0 } else { (s / n as f64).sqrt() };
        TrackingMetrics {
            space: space.to_owned(),
            rms: rms(self.sum, self.n),
            rms_second_half: (self.n_half > 0).then(|| rms(self.sum_half, self.n_half)),
            max: self.max,
            settle_s: self.settle_s,
            settle_tolerance: self.settle_tolerance,
        }
    }

    pub fn torque(&self) -> TorqueMetrics {
        let finite = |v: &[f64; MAX_JOINTS]| {
            if self.n == 0 {
                vec![0.0; self.joints]
            } else {
                v[..self.joints].to_vec()
            }
        };
        TorqueMetrics {
            max_nm: finite(&self.max_nm),
            min_nm: finite(&self.min_nm),
            chatter_nm: if self.chatter_steps == 0 {
                0.0
            } else {
                self.chatter / self.chatter_steps as f64
            },
        }
    }
}

/// What the networks learned: how far the controller's model terms were from the plant's true
/// ones in the controller's space, over the second half of the run (t_k >= duration / 2).
///
/// Each error is the rms over those ticks of the Frobenius norm of the difference (Euclidean
/// for G): sqrt(mean_k |M_hat_k - M_k|_F^2). The `*_true_rms` fields are the same rms of the
/// truth itself, the scale to read an error against (an error equal to it is no better than a
/// zero estimate). Units are those of the space: kg, kg/s, N in task space; kg m^2, kg m^2/s,
/// N m in joint space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelErrorMetrics {
    pub m_rms: f64,
    pub c_rms: f64,
    pub g_rms: f64,
    pub m_true_rms: f64,
    pub c_true_rms: f64,
    pub g_true_rms: f64,
}

impl ModelErrorMetrics {
    /// Each error as a fraction of its truth's rms (M, C, G); None where the truth is zero.
    pub fn relative(&self) -> [Option<f64>; 3] {
        let ratio = |e: f64, t: f64| (t > 0.0).then(|| e / t);
        [
            ratio(self.m_rms, self.m_true_rms),
            ratio(self.c_rms, self.c_true_rms),
            ratio(self.g_rms, self.g_true_rms),
        ]
    }
}

/// The terms of one tick for [`ModelErrorAccumulator::push`], each as (estimate, truth) with
/// the same row-major layout: M and C of m x m entries, G of m.
pub type ModelTerms<'a> = [(&'a [f64], &'a [f64]); 3];

/// Streaming form of [`ModelErrorMetrics`], fed one tick at a time without allocating, like
/// [`MetricsAccumulator`]: the offline runner feeds it from the trace, the real-time
/// supervisor can feed it from telemetry samples and its own evaluation of the true model.
#[derive(Debug, Clone, Copy)]
pub struct ModelErrorAccumulator {
    half_s: f64,
    /// Sums of squared error norms and squared truth norms over the second half: M, C, G.
    error_sq: [f64; 3],
    truth_sq: [f64; 3],
    n_half: usize,
}

impl ModelErrorAccumulator {
    pub fn new(duration_s: f64) -> Self {
        Self {
            half_s: 0.5 * duration_s,
            error_sq: [0.0; 3],
            truth_sq: [0.0; 3],
            n_half: 0,
        }
    }

    /// One tick at time `t`: the estimates the law used and the truth, in M, C, G order.
    pub fn push(&mut self, t: f64, terms: ModelTerms<'_>) {
        if t < self.half_s {
            return;
        }
        for (i, (estimate, truth)) in terms.into_iter().enumerate() {
            debug_assert_eq!(estimate.len(), truth.len(), "term {i}: shapes differ");
            for (e, v) in estimate.iter().zip(truth) {
                self.error_sq[i] += (e - v) * (e - v);
                self.truth_sq[i] += v * v;
            }
        }
        self.n_half += 1;
    }

    /// The metrics, or None when the run ended before its second half.
    pub fn metrics(&self) -> Option<ModelErrorMetrics> {
        if self.n_half == 0 {
            return None;
        }
        let rms = |sq: f64| (sq / self.n_half as f64).sqrt();
        Some(ModelErrorMetrics {
            m_rms: rms(self.error_sq[0]),
            c_rms: rms(self.error_sq[1]),
            g_rms: rms(self.error_sq[2]),
            m_true_rms: rms(self.truth_sq[0]),
            c_true_rms: rms(self.truth_sq[1]),
            g_true_rms: rms(self.truth_sq[2]),
        })
    }
}

/// The model errors of a recorded trace (its MHat/MTrue, CHat/CTrue, GHat/GTrue fields).
pub fn model_error(trace: &Trace, duration_s: f64) -> Option<ModelErrorMetrics> {
    model_error_of_rows(trace, duration_s, |_| true)
}

/// The same over the rows `keep` selects: those whose estimates were recorded, when a
/// recording keeps only every n-th (the rows between hold the last ones).
pub fn model_error_of_rows(
    trace: &Trace,
    duration_s: f64,
    keep: impl Fn(usize) -> bool,
) -> Option<ModelErrorMetrics> {
    let mut acc = ModelErrorAccumulator::new(duration_s);
    for row in (0..trace.tracked_rows()).filter(|r| keep(*r)) {
        let get = |f| trace.get(row, f);
        acc.push(
            get(Field::T)[0],
            [
                (get(Field::MHat), get(Field::MTrue)),
                (get(Field::CHat), get(Field::CTrue)),
                (get(Field::GHat), get(Field::GTrue)),
            ],
        );
    }
    acc.metrics()
}

/// The metrics of a recorded trace, over its tracking window.
pub fn of_trace(trace: &Trace, duration_s: f64, settle_tolerance: f64) -> MetricsAccumulator {
    let mut acc = MetricsAccumulator::new(trace.joints(), duration_s, settle_tolerance);
    for row in 0..trace.tracked_rows() {
        acc.push(
            trace.get(row, Field::T)[0],
            trace.get(row, Field::ENorm)[0],
            trace.get(row, Field::Tau),
        );
    }
    acc
}

pub fn tracking(
    trace: &Trace,
    space: &str,
    duration_s: f64,
    settle_tolerance: f64,
) -> TrackingMetrics {
    of_trace(trace, duration_s, settle_tolerance).tracking(space)
}

pub fn torque(trace: &Trace) -> TorqueMetrics {
    of_trace(trace, 0.0, 0.0).torque()
}

/// A metric for a table: `1.234e-4 m`, or `n/a` where the run has none.
pub fn format_metric(v: Option<f64>, unit: &str) -> String {
    v.map(|v| format!("{v:.3e} {unit}"))
        .unwrap_or_else(|| "n/a".into())
}
