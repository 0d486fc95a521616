//! The plant-adapter contract and the simulator behind it.
//!
//! An adapter is built from the cell config, `start` brings it to operation (for drives:
//! NMT, SDO set-up, enable; for the simulator: nothing), then once per cycle `cycle` applies
//! the torque for this period and yields the next measured state. `safe_stop` latches the stop
//! and every later cycle executes it, whatever torque it is given: the stop must work with the
//! controller dead. Everything a cycle needs is allocated by `start`.

use nalgebra::DVector;
use nerve_config::CellConfig;

use crate::plant::{Plant, PlantError, SimPlant};

/// How the adapter is doing.
#[derive(Debug, Clone, PartialEq)]
pub enum Health {
    Ok,
    /// Working, with something to count (e.g. dropped frames).
    Degraded {
        detail: String,
    },
    Faulted {
        reason: String,
    },
}

pub trait PlantAdapter {
    fn joints(&self) -> usize;
    /// Brings the plant to operation; may take seconds on hardware.
    fn start(&mut self) -> Result<(), PlantError>;
    /// The measured state at the current tick.
    fn state(&self) -> (&DVector<f64>, &DVector<f64>);
    /// Applies `tau` (already clamped by the caller) over one period, or executes the stop
    /// once one is latched; returns the torque actually applied.
    fn cycle(&mut self, tau: &DVector<f64>) -> Result<&DVector<f64>, PlantError>;
    /// Latches a safe stop.
    fn safe_stop(&mut self);
    fn is_stopped(&self) -> bool;
    /// Whether the stop has completed (joints at rest and held).
    fn at_rest(&self) -> bool;
    fn health(&self) -> Health;
}

/// The simulator as a plant adapter. Its safe stop is a brake: every joint decelerates at
/// `plant.brake_deceleration` (the brake's saturated torque, whatever gravity and the arm's
/// own motion do) until it stands, then the joints are held where they are.
pub struct SimAdapter {
    plant: SimPlant,
    deceleration: f64,
    stopped: bool,
    locked: bool,
    applied: DVector<f64>,
    fault: Option<String>,
}

impl SimAdapter {
    pub fn from_config(cell: &CellConfig) -> Self {
        Self {
            plant: SimPlant::from_config(cell),
            deceleration: cell.plant.brake_deceleration,
            stopped: false,
            locked: false,
            applied: DVector::zeros(cell.joints()),
            fault: None,
        }
    }

    pub fn plant(&self) -> &SimPlant {
        &self.plant
    }
}

impl PlantAdapter for SimAdapter {
    fn joints(&self) -> usize {
        self.plant.joints()
    }

    fn start(&mut self) -> Result<(), PlantError> {
        Ok(())
    }

    fn state(&self) -> (&DVector<f64>, &DVector<f64>) {
        self.plant.state()
    }

    fn cycle(&mut self, tau: &DVector<f64>) -> Result<&DVector<f64>, PlantError> {
        if self.locked {
            self.applied.fill(0.0);
            self.plant.hold();
            return Ok(&self.applied);
        }
        if self.stopped {
            self.locked = self.plant.brake_step(self.deceleration, &mut self.applied);
            return Ok(&self.applied);
        }
        self.applied.copy_from(tau);
        if let Err(e) = self.plant.step(&self.applied) {
            self.fault = Some(e.to_string());
            return Err(e);
        }
        Ok(&self.applied)
    }

    fn safe_stop(&mut self) {
        self.stopped = true;
    }

    fn is_stopped(&self) -> bool {
        self.stopped
    }

    fn at_rest(&self) -> bool {
        self.locked
    }

    fn health(&self) -> Health {
        match &self.fault {
            Some(reason) => Health::Faulted {
                reason: reason.clone(),
            },
            None => Health::Ok,
        }
    }
}
