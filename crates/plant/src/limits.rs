//! The hardware torque limit: the last thing between the controller and the joints.

use nerve_config::CellConfig;
use nerve_model::MAX_JOINTS;

/// `robot.torque_limit` per joint (infinite where the cell sets none), applied by the
/// real-time plant and the offline runner alike, so both apply the same torques.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLimit {
    max: [f64; MAX_JOINTS],
    joints: usize,
}

impl TorqueLimit {
    pub fn from_cell(cell: &CellConfig) -> Self {
        let joints = cell.joints();
        let mut max = [f64::INFINITY; MAX_JOINTS];
        if let Some(limit) = &cell.robot.torque_limit {
            max[..joints].copy_from_slice(&limit.resolve(joints));
        }
        Self { max, joints }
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
}
