//! The plant simulator and the offline runner.
//!
//! [`SimPlant`] integrates the true robot (fixed-step RK4, zero-order-hold torque, `substeps`
//! per control period) with the cell's scenario from `[plant.sim]`: viscous and Coulomb
//! friction, disturbance torques, payload changes, an actuation delay of whole periods and,
//! through `[controller.nominal]`, a model the controller gets wrong. [`SimAdapter`] puts it
//! behind nerve-plant's [`nerve_plant::PlantAdapter`] contract, with a brake as its safe stop,
//! for the real-time plant process.
//!
//! [`run_offline`] couples a [`nerve_control::Controller`] and the plant in one process and
//! records every tick into a [`nerve_report::Trace`]: what `nerve sim` runs, and the reference
//! the real-time lockstep mode must reproduce bit for bit (the same torque limit, the same
//! delay, the same applied torques).

mod adapter;
mod plant;
mod runner;

pub use adapter::SimAdapter;
pub use plant::{Disturbance, PayloadChange, PayloadSchedule, PlantError, SimPlant};
pub use runner::{OfflineRun, RunError, Tick, TickRecorder, run_offline};
