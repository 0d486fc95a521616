//! The simulator behind the plant-adapter contract (nerve-plant).

use nalgebra::DVector;
use nerve_config::CellConfig;
use nerve_plant::{
    FaultKind, Health, HealthStatus, Measurement, PlantAdapter, PlantFault, StartError,
};

use crate::plant::{PlantError, SimPlant};

/// The simulator as a plant adapter. Its safe stop is a brake: every joint decelerates at
/// `plant.sim.brake_deceleration` (the brake's saturated torque, whatever gravity and the
/// arm's own motion do) until it stands, then the joints are held where they are.
pub struct SimAdapter {
    plant: SimPlant,
    deceleration: f64,
    stopping: bool,
    locked: bool,
    /// The command as a vector for the integrator, allocated once.
    commanded: DVector<f64>,
    fault: Option<PlantFault>,
}

impl SimAdapter {
    pub fn from_config(cell: &CellConfig) -> Self {
        Self {
            plant: SimPlant::from_config(cell),
            deceleration: cell.sim().brake_deceleration,
            stopping: false,
            locked: false,
            commanded: DVector::zeros(cell.joints()),
            fault: None,
        }
    }
}

fn fault(e: PlantError) -> PlantFault {
    let (kind, t_s) = match e {
        PlantError::NonFiniteState { t_s } => (FaultKind::NonFiniteState, t_s),
        PlantError::SingularInertia { t_s } => (FaultKind::SingularInertia, t_s),
    };
    PlantFault {
        kind,
        joint: None,
        code: None,
        t_s,
    }
}

impl PlantAdapter for SimAdapter {
    fn kind(&self) -> &'static str {
        nerve_config::AdapterKind::Sim.name()
    }

    fn joints(&self) -> usize {
        self.plant.joints()
    }

    fn supports_lockstep(&self) -> bool {
        true
    }

    fn start(&mut self) -> Result<(), StartError> {
        Ok(())
    }

    fn measure(&mut self, _deadline_ns: u64) -> Result<Measurement, PlantFault> {
        // The integrator ended the last period at this tick's state.
        Ok(Measurement::Complete)
    }

    fn state(&self) -> (&[f64], &[f64]) {
        let (q, dq) = self.plant.state();
        (q.as_slice(), dq.as_slice())
    }

    fn apply(&mut self, tau: &[f64]) -> Result<&[f64], PlantFault> {
        if let Some(f) = self.fault {
            return Err(f);
        }
        if self.locked {
            self.plant.hold();
        } else if self.stopping {
            self.locked = self.plant.brake_step(self.deceleration);
        } else {
            self.commanded.as_mut_slice().copy_from_slice(tau);
            if let Err(e) = self.plant.step(&self.commanded) {
                let f = fault(e);
                self.fault = Some(f);
                return Err(f);
            }
        }
        Ok(self.plant.applied().as_slice())
    }

    fn safe_stop(&mut self) {
        self.stopping = true;
    }

    fn is_stopping(&self) -> bool {
        self.stopping
    }

    fn at_rest(&self) -> bool {
        self.locked
    }

    fn stop(&mut self) -> Result<(), PlantFault> {
        // Nothing to disable: the simulated arm stays where it is.
        Ok(())
    }

    fn health(&self) -> Health {
        Health {
            status: if self.fault.is_some() {
                HealthStatus::Faulted
            } else {
                HealthStatus::Ok
            },
            fault: self.fault,
            ..Health::default()
        }
    }
}
