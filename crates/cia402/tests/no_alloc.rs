//! A cycle makes no heap allocation, on the master's side and on the simulated drives',
//! through every path: a normal cycle, missing TPDOs, an EMCY, a statusword fault, a bus
//! error, quick stop, disable, at-rest checks, heartbeats on both sides and a drive's
//! heartbeat consumer firing when the master goes quiet.

mod common;

use std::time::Duration;

use common::*;
use nerve_alloc_count::{CountingAllocator, allocations_in};
use nerve_can::{CanBus, ErrorFrame, Frame, error_class};
use nerve_cia402::{CycleFault, DriveFaults, DriveState, EmcyFault};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn cycles_allocate_nothing_on_any_path() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[0].faults = DriveFaults {
        tpdo_drop_fraction: 0.2,
        drop_seed: 3,
        emcy: Some(EmcyFault {
            at_ns: 300_000_000,
            code: 0x2310,
        }),
        ..Default::default()
    };
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    let mut stranger = c.bus.endpoint();
    let bus_off = Frame::Error(ErrorFrame::new(error_class::BUS_OFF, [0; 8]).unwrap());

    let (seen, count) = allocations_in(|| {
        let mut seen = [0u32; 4];
        for k in 0..600 {
            if k == 100 {
                stranger.send(&bus_off).unwrap();
            }
            if k == 400 {
                c.quick_stop();
            }
            if k == 550 {
                c.disable();
            }
            match c.cycle_in_place(&[3.0, -3.0]) {
                Ok(_) => seen[0] += 1,
                Err(CycleFault::Missing(_)) => seen[1] += 1,
                Err(CycleFault::Emergency { .. } | CycleFault::DriveFault { .. }) => seen[2] += 1,
                Err(CycleFault::Bus(_)) => seen[3] += 1,
                Err(other) => panic!("{other:?}"),
            }
            let _ = c.master.at_rest();
            let _ = c.master.is_disabled();
        }
        // The master goes quiet: the drives' consumers fire and they stop on their own.
        c.master_alive = false;
        c.idle(Duration::from_millis(300));
        seen
    });
    assert_eq!(
        count, 0,
        "allocations in 600 cycles and 300 ms of drive time"
    );
    assert!(
        seen.iter().all(|&n| n > 0),
        "every path was taken: {seen:?}"
    );
    assert!(
        c.nodes[1]
            .drive
            .status()
            .heartbeat_consumer_fired_at_ns
            .is_some()
    );
    assert_eq!(
        c.nodes[1].drive.status().state,
        DriveState::SwitchOnDisabled
    );
}
