//! The hardware torque limit and slew: the last thing between the controller and the joints.

use nerve_config::CellConfig;
use nerve_model::MAX_JOINTS;

/// `robot.torque_limit` per joint (infinite where the cell sets none) and
/// `robot.torque_rate_limit` (N m per tick; infinite where none), applied by the real-time
/// plant and the offline runner alike, so both apply the same torques.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLimit {
    max: [f64; MAX_JOINTS],
    rate: [f64; MAX_JOINTS],
    joints: usize,
}

impl TorqueLimit {
    pub fn from_cell(cell: &CellConfig) -> Self {
        let joints = cell.joints();
        let mut max = [f64::INFINITY; MAX_JOINTS];
        if let Some(limit) = &cell.robot.torque_limit {
            max[..joints].copy_from_slice(&limit.resolve(joints));
        }
        let mut rate = [f64::INFINITY; MAX_JOINTS];
        if let Some(limit) = &cell.robot.torque_rate_limit {
            rate[..joints].copy_from_slice(&limit.resolve(joints));
        }
        Self { max, rate, joints }
    }

    /// Every joint's bound, N m.
    pub fn per_joint(&self) -> &[f64] {
        &self.max[..self.joints]
    }

    /// Clamps each joint to its bound. Non-finite values are the caller's to catch first:
    /// a clamp would turn NaN into NaN and infinity into the limit, hiding the fault.
    pub fn clamp(&self, tau: &mut [f64]) {
        for (v, max) in tau.iter_mut().zip(&self.max) {
            *v = v.clamp(-max, *max);
        }
    }

    /// Moves each joint's (clamped) torque at most the rate limit away from `previous`, the
    /// torque applied over the tick before; true if it changed any.
    pub fn slew(&self, previous: &[f64], tau: &mut [f64]) -> bool {
        let mut acted = false;
        for ((v, p), rate) in tau.iter_mut().zip(previous).zip(&self.rate) {
            let limited = v.clamp(p - rate, p + rate);
            acted |= limited != *v;
            *v = limited;
        }
        acted
    }

    /// [`TorqueLimit::clamp`], then [`TorqueLimit::slew`] from `previous`: what the plant
    /// does to every torque it takes; true if the slew acted.
    pub fn shape(&self, previous: &[f64], tau: &mut [f64]) -> bool {
        self.clamp(tau);
        self.slew(previous, tau)
    }
}
