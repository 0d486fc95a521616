//! The plant simulator and the offline runner.
//!
//! [`SimPlant`] integrates the true robot (fixed-step RK4, zero-order-hold torque, `substeps`
//! per control period) with the cell's scenario: viscous and Coulomb friction, disturbance
//! torques, payload changes and, through `[controller.nominal]`, a model the controller gets
//! wrong. It implements [`Plant`], the interface a hardware adapter implements too.
//!
//! [`run_offline`] couples a [`nerve_control::Controller`] and the plant in one process and
//! records every tick into a [`nerve_report::Trace`]: what `nerve sim` runs, and the reference
//! the real-time lockstep mode must reproduce bit for bit.

mod adapter;
mod plant;
mod runner;

pub use adapter::{Health, PlantAdapter, SimAdapter};
pub use plant::{Disturbance, PayloadChange, Plant, PlantError, SimPlant};
pub use runner::{OfflineRun, RunError, Tick, TickRecorder, run_offline};
