//! Reference trajectories: position, velocity and acceleration at any time, in closed form.

use std::f64::consts::TAU;

use nalgebra::DVector;
use nerve_config::{CellConfig, TrajectoryKind};

use crate::placement::Coverage;

/// Position, velocity and acceleration of the reference at one tick, in the controller's
/// space: what [`crate::Controller::step`] tracks and the error evaluator measures against.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub p: DVector<f64>,
    pub v: DVector<f64>,
    pub a: DVector<f64>,
}

impl Reference {
    /// A zero reference of dimension `dim`.
    pub fn new(dim: usize) -> Self {
        Self {
            p: DVector::zeros(dim),
            v: DVector::zeros(dim),
            a: DVector::zeros(dim),
        }
    }

    /// The trajectory at `t` (allocation-free).
    pub fn sample(&mut self, trajectory: &Trajectory, t: f64) {
        trajectory.sample(t, &mut self.p, &mut self.v, &mut self.a);
    }
}

/// A desired motion in the controller's space (task or joint).
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    /// centre + radius (cos wt, sin wt), w = 2 pi f: the paper's path.
    Circle {
        centre: [f64; 2],
        radius: f64,
        omega: f64,
    },
    /// offset_i + amplitude_i sin(w_i t + phase_i) per joint.
    JointSine {
        offset: Vec<f64>,
        amplitude: Vec<f64>,
        omega: Vec<f64>,
        phase: Vec<f64>,
    },
    /// Minimum-jerk blend start -> goal over [start_s, start_s + duration_s], held outside it.
    MinJerk {
        start: Vec<f64>,
        goal: Vec<f64>,
        start_s: f64,
        duration_s: f64,
    },
}

impl Trajectory {
    /// The trajectory of a validated cell config; `None` for `kind = "hold"` (the cell holds
    /// until commanded).
    pub fn from_config(cell: &CellConfig) -> Option<Self> {
        let t = &cell.trajectory;
        let n = cell.joints();
        Some(match t.kind {
            TrajectoryKind::Hold => return None,
            TrajectoryKind::Circle => Trajectory::Circle {
                centre: t.centre.expect("validated"),
                radius: t.radius.expect("validated"),
                omega: TAU * t.frequency_hz.as_ref().expect("validated").values()[0],
            },
            TrajectoryKind::JointSine => Trajectory::JointSine {
                offset: t.offset.as_ref().expect("validated").resolve(n),
                amplitude: t.amplitude.as_ref().expect("validated").resolve(n),
                omega: t
                    .frequency_hz
                    .as_ref()
                    .expect("validated")
                    .resolve(n)
                    .iter()
                    .map(|f| TAU * f)
                    .collect(),
                phase: t
                    .phase_rad
                    .as_ref()
                    .map(|p| p.resolve(n))
                    .unwrap_or_else(|| vec![0.0; n]),
            },
            TrajectoryKind::MinJerk => Trajectory::MinJerk {
                start: t.start.clone().expect("validated"),
                goal: t.goal.clone().expect("validated"),
                start_s: t.start_s.unwrap_or(0.0),
                duration_s: t.duration_s.expect("validated"),
            },
        })
    }

    /// Dimension of the space the trajectory lives in.
    pub fn dim(&self) -> usize {
        match self {
            Trajectory::Circle { .. } => 2,
            Trajectory::JointSine { offset, .. } => offset.len(),
            Trajectory::MinJerk { start, .. } => start.len(),
        }
    }

    /// The range the trajectory covers over [0, duration_s], sampled every `step_s` (the control
    /// period: what the controller will see of it).
    pub fn coverage(&self, duration_s: f64, step_s: f64) -> Coverage {
        let n = self.dim();
        let (mut p, mut v, mut a) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
        let mut coverage = Coverage {
            position: vec![[f64::INFINITY, f64::NEG_INFINITY]; n],
            velocity: vec![[f64::INFINITY, f64::NEG_INFINITY]; n],
        };
        let samples = (duration_s / step_s).round().max(0.0) as u64;
        for k in 0..=samples {
            self.sample(k as f64 * step_s, &mut p, &mut v, &mut a);
            for i in 0..n {
                for (range, x) in [
                    (&mut coverage.position[i], p[i]),
                    (&mut coverage.velocity[i], v[i]),
                ] {
                    range[0] = range[0].min(x);
                    range[1] = range[1].max(x);
                }
            }
        }
        coverage
    }

    /// Writes the desired position, velocity and acceleration at time `t`.
    pub fn sample(
        &self,
        t: f64,
        p: &mut DVector<f64>,
        dp: &mut DVector<f64>,
        ddp: &mut DVector<f64>,
    ) {
        match self {
            Trajectory::Circle {
                centre,
                radius,
                omega,
            } => {
                let (s, c) = (omega * t).sin_cos();
                let (r, w) = (*radius, *omega);
                p[0] = centre[0] + r * c;
                p[1] = centre[1] + r * s;
                dp[0] = -r * w * s;
                dp[1] = r * w * c;
                ddp[0] = -r * w * w * c;
                ddp[1] = -r * w * w * s;
            }
            Trajectory::JointSine {
                offset,
                amplitude,
                omega,
                phase,
            } => {
                for i in 0..offset.len() {
                    let (s, c) = (omega[i] * t + phase[i]).sin_cos();
                    p[i] = offset[i] + amplitude[i] * s;
                    dp[i] = amplitude[i] * omega[i] * c;
                    ddp[i] = -amplitude[i] * omega[i] * omega[i] * s;
                }
            }
            Trajectory::MinJerk {
                start,
                goal,
                start_s,
                duration_s,
            } => {
                let d = *duration_s;
                let tau = ((t - start_s) / d).clamp(0.0, 1.0);
                let moving = t > *start_s && t < start_s + d;
                // s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its derivatives in t.
                let (t2, t3) = (tau * tau, tau * tau * tau);
                let s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
                let ds = if moving {
                    30.0 * t2 * (1.0 - tau) * (1.0 - tau) / d
                } else {
                    0.0
                };
                let dds = if moving {
                    60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (d * d)
                } else {
                    0.0
                };
                for i in 0..start.len() {
                    let delta = goal[i] - start[i];
                    p[i] = start[i] + delta * s;
                    dp[i] = delta * ds;
                    ddp[i] = delta * dds;
                }
            }
        }
    }
}
