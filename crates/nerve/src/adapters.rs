//! The one place that turns `[plant] adapter` into a plant adapter.

use nerve_config::{AdapterKind, CellConfig};
use nerve_plant::PlantAdapter;
use nerve_sim::SimAdapter;

/// The cell's plant adapter, built (not yet started).
pub fn build(cell: &CellConfig) -> Box<dyn PlantAdapter> {
    match cell.plant.adapter {
        AdapterKind::Sim => Box::new(SimAdapter::from_config(cell)),
    }
}
