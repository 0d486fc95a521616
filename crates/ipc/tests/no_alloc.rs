//! Publishing, receiving, notifying and waiting make no heap allocation once the ports are
//! open (iceoryx2 0.9.3; the reason nerve does not use 0.10.0, which allocates per loan).

use nerve_alloc_count::{CountingAllocator, allocations};
use std::time::Duration;

use nerve_ipc::{
    CellIdentity, Ports, Role, StateSample, TelemetrySample, TorqueSample, VerdictSample,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn a_cycle_of_every_role_is_allocation_free() {
    let ns = format!("test-{}-noalloc", std::process::id());
    let plant = Ports::open(&ns, Role::Plant, &cell(), true, true).unwrap();
    let controller = Ports::open(&ns, Role::Controller, &cell(), true, true).unwrap();
    let supervisor = Ports::open(&ns, Role::Supervisor, &cell(), true, true).unwrap();
    let cycle = |seq: u64| {
        plant
            .publish_state(&StateSample {
                seq,
                ..Default::default()
            })
            .unwrap();
        assert!(
            controller
                .wait_state_event(Duration::from_millis(100))
                .unwrap()
        );
        let s = controller.receive_state().unwrap().unwrap();
        controller
            .publish_torque(&TorqueSample {
                seq: s.seq,
                ..Default::default()
            })
            .unwrap();
        controller
            .publish_telemetry(&TelemetrySample {
                seq,
                ..Default::default()
            })
            .unwrap();
        assert!(plant.wait_torque_event(Duration::from_millis(100)).unwrap());
        assert_eq!(plant.receive_torque().unwrap().unwrap().seq, seq);
        while supervisor.receive_state().unwrap().is_some() {}
        while supervisor.receive_torque().unwrap().is_some() {}
        while supervisor.receive_telemetry().unwrap().is_some() {}
        supervisor
            .publish_verdict(&VerdictSample {
                seq,
                ..Default::default()
            })
            .unwrap();
        assert_eq!(plant.receive_verdict().unwrap().unwrap().seq, seq);
        while controller.receive_verdict().unwrap().is_some() {}
        // A timed-out wait is part of a cycle too.
        assert!(
            !controller
                .wait_state_event(Duration::from_micros(100))
                .unwrap()
        );
    };
    for seq in 0..10 {
        cycle(seq);
    }
    let before = allocations();
    for seq in 10..3000 {
        cycle(seq);
    }
    assert_eq!(allocations() - before, 0, "allocations in 2990 cycles");
}

fn cell() -> CellIdentity {
    CellIdentity {
        name: "test-cell".into(),
        fingerprint: 0x1234,
    }
}
