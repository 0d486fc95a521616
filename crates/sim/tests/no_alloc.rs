//! A controller step, a plant step and a recorded tick make no heap allocation: a counting
//! global allocator watches real cycles of every controller kind and both robot models.

use nerve_alloc_count::{CountingAllocator, allocations};
use std::path::PathBuf;

use nalgebra::DVector;
use nerve_config::CellConfig;
use nerve_control::Controller;
use nerve_motion::{Motion, SpaceMap};
use nerve_report::Trace;
use nerve_sim::{SimPlant, Tick, TickRecorder};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn config(name: &str) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Counts allocations over `ticks` closed-loop ticks of a cell, everything built beforehand:
/// the generator's reference and the controller's step count as the controller's.
fn allocations_per_run(cell: &CellConfig, ticks: u64) -> (u64, u64, u64) {
    let mut plant = SimPlant::from_config(cell);
    let mut controller = Controller::from_config(cell);
    let mut motion = Motion::new(cell);
    let mut space = SpaceMap::new(cell);
    let mut recorder = TickRecorder::new(cell);
    let mut trace = Trace::with_capacity(
        cell.joints(),
        cell.space_dim(),
        cell.task_dim(),
        ticks as usize,
    );
    let mut tau = DVector::zeros(cell.joints());
    let (mut in_controller, mut in_plant, mut in_recorder) = (0, 0, 0);
    for k in 0..ticks {
        let t = k as f64 / cell.timing.rate_hz;
        let before = allocations();
        let (q, dq) = plant.state();
        if k == 0 {
            let (p, v) = space.map(q.as_slice(), dq.as_slice());
            motion.start(0, &p, &v);
        }
        let reference = motion.reference(k);
        controller.step(reference, q, dq, &mut tau);
        let after_controller = allocations();
        recorder.record(
            &mut trace,
            plant.robot(),
            Tick {
                t,
                q,
                dq,
                tau: &tau,
            },
            reference,
            controller.telemetry(),
        );
        let after_recorder = allocations();
        plant.step(&tau).unwrap();
        let after_plant = allocations();
        in_controller += after_controller - before;
        in_recorder += after_recorder - after_controller;
        in_plant += after_plant - after_recorder;
    }
    (in_controller, in_plant, in_recorder)
}

#[test]
fn the_counter_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert_eq!(allocations() - before, 1);
    drop(v);
}

#[test]
fn cycles_of_every_cell_are_allocation_free() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    assert!(names.len() >= 20, "{names:?}");
    for name in &names {
        let mut cell = config(name);
        // Long enough to cross the payload change at t = 5 s of the robust cell.
        let ticks = 6000;
        cell.timing.duration_s = Some(ticks as f64 / cell.timing.rate_hz);
        let (controller, plant, recorder) = allocations_per_run(&cell, ticks);
        assert_eq!(
            (controller, plant, recorder),
            (0, 0, 0),
            "{name}: allocations in controller, plant, recorder"
        );
    }
}
