//! Trajectory-tracking controllers for planar manipulators and their reference trajectories.
//!
//! [`Controller`] is the paper's adaptive RBF neural-network controller (GL-matrix form, eqs.
//! 10-13 as corrected in `shared/MODEL.md`) in task or joint space, and the classical
//! baselines (PD, PD + nominal gravity, nominal computed torque) on the same interface and in
//! the same sliding-variable frame, so comparisons change one thing at a time.
//!
//! Beyond the paper, opt-in per cell so that the paper's configuration stays the reference:
//! centres and widths placed from the reference trajectory (`placement = "auto"`, module
//! `placement`), and an M_hat held symmetric and between two multiples of the nominal
//! inertia (`inertia_bounds`, [`RbfNetworks`]'s docs give the reasoning and the guidance on
//! leakage and weight projection).
//!
//! Lifecycle: built once from a validated [`nerve_config::CellConfig`] (every buffer allocated
//! there), then [`Controller::step`] once per tick, which never allocates: the same object runs
//! inside the offline simulator and, unchanged, inside the real-time controller process.

mod controller;
mod evaluator;
mod placement;
mod rbf;
mod spd;
mod trajectory;

pub use controller::{Controller, Robust, Telemetry};
pub use evaluator::ErrorEvaluator;
pub use placement::{Basis, Coverage, Layout};
pub use rbf::RbfNetworks;
pub use spd::jacobi_eigen;
pub use trajectory::{Reference, Trajectory};
