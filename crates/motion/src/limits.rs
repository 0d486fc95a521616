//! The generator's per-axis limits in the controller's space.

use nerve_config::CellConfig;
use nerve_model::MAX_JOINTS;

/// Velocity, acceleration and jerk bounds per axis (m, m/s, ... in task space; rad, rad/s,
/// ... in joint space), from `[motion]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub dim: usize,
    pub velocity: [f64; MAX_JOINTS],
    pub acceleration: [f64; MAX_JOINTS],
    pub jerk: [f64; MAX_JOINTS],
}

/// Fractions (0, 1] of the velocity and acceleration limits a command asks for (the jerk
/// limit scales with the acceleration's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scaling {
    pub velocity: f64,
    pub acceleration: f64,
}

impl Scaling {
    /// The whole of the limits.
    pub const FULL: Scaling = Scaling {
        velocity: 1.0,
        acceleration: 1.0,
    };

    /// Whether both fractions are in (0, 1] (NaN is not).
    pub fn is_valid(&self) -> bool {
        [self.velocity, self.acceleration]
            .iter()
            .all(|s| *s > 0.0 && *s <= 1.0)
    }
}

impl Limits {
    /// The limits of a validated cell (one with `[motion]`).
    pub fn from_cell(cell: &CellConfig) -> Self {
        let dim = cell.space_dim();
        let m = cell.motion.as_ref().expect("a validated cell has [motion]");
        let fill = |v: Vec<f64>| {
            let mut out = [0.0; MAX_JOINTS];
            out[..dim].copy_from_slice(&v);
            out
        };
        Self {
            dim,
            velocity: fill(m.max_velocity.resolve(dim)),
            acceleration: fill(m.max_acceleration.resolve(dim)),
            jerk: fill(m.max_jerk.resolve(dim)),
        }
    }

    /// These limits at a command's scaling.
    pub fn scaled(&self, s: Scaling) -> Self {
        let mut out = *self;
        for i in 0..self.dim {
            out.velocity[i] *= s.velocity;
            out.acceleration[i] *= s.acceleration;
            out.jerk[i] *= s.acceleration;
        }
        out
    }
}
