//! The one place that turns `[plant] adapter` into a plant adapter.

use std::path::Path;

use nerve_cia402::Cia402Adapter;
use nerve_config::{AdapterKind, CellConfig, Problem};
use nerve_plant::{PlantAdapter, StartError};
use nerve_sim::SimAdapter;

/// The cell's plant adapter, built (not yet started). A CiA 402 adapter opens its bus here
/// and records it into `<out>/can.log`.
pub fn build(cell: &CellConfig, out: Option<&Path>) -> Result<Box<dyn PlantAdapter>, StartError> {
    Ok(match cell.plant.adapter {
        AdapterKind::Sim => Box::new(SimAdapter::from_config(cell)),
        AdapterKind::Cia402 => Box::new(Cia402Adapter::from_config(
            cell,
            out.map(|d| d.join("can.log")).as_deref(),
        )?),
    })
}

/// What the libraries find wrong with a cell beyond its own file's checks: the adapters'
/// protocols (a CiA 402 bus over its load, a torque limit a drive cannot carry) and the
/// motion generator (an approached trajectory outside `[motion]`, a script command the cell
/// would refuse); checked whenever a process loads it.
pub fn problems(cell: &CellConfig) -> Vec<Problem> {
    let mut problems = nerve_cia402::cell::problems(cell);
    problems.extend(nerve_motion::problems(cell));
    problems
}
