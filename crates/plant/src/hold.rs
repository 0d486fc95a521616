//! What the plant commands while the controller's torque is missing.
//!
//! Between a missed deadline and the stop that `plant.max_missed_cycles` latches, a torque
//! interface usually holds the last torque it was sent. On a light joint that is not safe: the
//! UR5e's wrist 3 has 1.3e-4 kg m^2 about its axis, so a held 0.1 N m that the controller
//! would have taken back a tick later is 770 rad/s^2, and 20 missed ticks are 15 rad/s. The
//! plant knows the arm (the cell's `[robot]`), so over a run of misses it blends from the last
//! torque it took to a hold law that keeps the arm where it is:
//!
//! ```text
//! tau_hold = g(q) - M(q) dq / plant.miss_damping_s
//! tau_m    = w^m tau_last + (1 - w^m) tau_hold,   w = exp(-T / plant.miss_fade_s)
//! ```
//!
//! for the m-th miss in a row (the blend is [`SafetyPolicy`](crate::SafetyPolicy)'s; this
//! module computes `tau_hold` at the measured state). With gravity compensated the hold law is
//! passive, dE/dt = dq^T (tau - g) = -dq^T M dq / miss_damping_s <= 0, whatever the arm's
//! coupling: it only takes energy out. The arm then moves by ddq = -dq / miss_damping_s -
//! M^-1 C dq: the braking is the same in every direction, the Coriolis and centripetal
//! coupling left as it is (compensating it too would make the decay exact for an exact model
//! but feed the model's C errors in at speed, and lose the passivity argument). Scaled by the
//! mass matrix, the UR5e's wrist 3 gets about 1/20 000 of the shoulder's torque for the same
//! braking. A model that leaves out the drives' rotor inertia brakes a real arm more slowly
//! than that, never harder. The brake may be no faster than the cell's actuation delay allows
//! without overshoot ([`CellConfig::min_miss_damping_periods`]).
//!
//! Everything is allocated in [`MissHold::new`]; [`MissHold::target`] writes into its own
//! buffers (the models are allocation-free per call for the caller's buffers).

use nalgebra::{DMatrix, DVector};
use nerve_config::CellConfig;
use nerve_model::{MAX_JOINTS, Manipulator, Robot};

/// The hold law of the cell's arm (see the module docs).
#[derive(Debug, Clone)]
pub struct MissHold {
    robot: Robot,
    /// 1 / plant.miss_damping_s.
    damping_rate: f64,
    q: DVector<f64>,
    dq: DVector<f64>,
    g: DVector<f64>,
    m: DMatrix<f64>,
    tau: [f64; MAX_JOINTS],
}

impl MissHold {
    /// The hold law of `robot` braking with time constant `damping_s`.
    pub fn new(robot: Robot, damping_s: f64) -> Self {
        let n = robot.dof();
        Self {
            robot,
            damping_rate: 1.0 / damping_s,
            q: DVector::zeros(n),
            dq: DVector::zeros(n),
            g: DVector::zeros(n),
            m: DMatrix::zeros(n, n),
            tau: [0.0; MAX_JOINTS],
        }
    }

    /// The hold law of a validated cell: its arm as `[robot]` describes it (the URDF, or the
    /// planar model's masses and lengths), braking with `plant.miss_damping_s`.
    pub fn from_cell(cell: &CellConfig) -> Self {
        Self::new(cell.plant_robot(), cell.miss_damping_s())
    }

    /// tau_hold at the measured state. A measurement that is not finite on any joint gives no
    /// target (NaN on every joint: M and g need the whole state), which the policy reads as
    /// "keep the command as it is".
    pub fn target(&mut self, q: &[f64], dq: &[f64]) -> &[f64] {
        let n = self.q.len();
        self.q.copy_from_slice(&q[..n]);
        self.dq.copy_from_slice(&dq[..n]);
        if self.q.iter().chain(self.dq.iter()).any(|v| !v.is_finite()) {
            self.tau[..n].fill(f64::NAN);
            return &self.tau[..n];
        }
        self.robot.gravity(&self.q, &mut self.g);
        self.robot.mass_matrix(&self.q, &mut self.m);
        for i in 0..n {
            let mut braking = 0.0;
            for j in 0..n {
                braking += self.m[(i, j)] * self.dq[j];
            }
            self.tau[i] = self.g[i] - braking * self.damping_rate;
        }
        &self.tau[..n]
    }
}
