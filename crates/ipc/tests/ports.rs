//! The services of a cell as the three processes see them, exercised in one process.

use nerve_ipc::{CellIdentity, Ports, Role, StateSample, TorqueSample, VerdictSample};

fn namespace(test: &str) -> String {
    format!("test-{}-{test}", std::process::id())
}

#[test]
fn every_role_receives_what_it_subscribes_to() {
    let ns = namespace("roles");
    let plant = Ports::open(&ns, Role::Plant, &cell(), false, false).unwrap();
    let controller = Ports::open(&ns, Role::Controller, &cell(), false, false).unwrap();
    let supervisor = Ports::open(&ns, Role::Supervisor, &cell(), false, false).unwrap();
    assert_eq!(plant.peers_of_plant_present(), (true, true));

    let state = StateSample {
        seq: 7,
        joints: 2,
        ..Default::default()
    };
    plant.publish_state(&state).unwrap();
    assert_eq!(controller.receive_state().unwrap().map(|s| s.seq), Some(7));
    assert_eq!(supervisor.receive_state().unwrap().map(|s| s.seq), Some(7));

    controller
        .publish_torque(&TorqueSample {
            seq: 7,
            ..Default::default()
        })
        .unwrap();
    assert_eq!(plant.receive_torque().unwrap().map(|t| t.seq), Some(7));
    assert_eq!(supervisor.receive_torque().unwrap().map(|t| t.seq), Some(7));

    supervisor
        .publish_verdict(&VerdictSample {
            seq: 7,
            ..Default::default()
        })
        .unwrap();
    assert_eq!(plant.receive_verdict().unwrap().map(|v| v.seq), Some(7));
    assert_eq!(
        controller.receive_verdict().unwrap().map(|v| v.seq),
        Some(7)
    );
}

#[test]
fn a_plant_that_starts_last_reaches_everyone() {
    let ns = namespace("order");
    let supervisor = Ports::open(&ns, Role::Supervisor, &cell(), false, false).unwrap();
    let controller = Ports::open(&ns, Role::Controller, &cell(), false, false).unwrap();
    let plant = Ports::open(&ns, Role::Plant, &cell(), false, false).unwrap();
    for seq in 0..3 {
        plant
            .publish_state(&StateSample {
                seq,
                ..Default::default()
            })
            .unwrap();
    }
    assert_eq!(controller.receive_state().unwrap().map(|s| s.seq), Some(0));
    let mut seen = Vec::new();
    while let Some(s) = supervisor.receive_state().unwrap() {
        seen.push(s.seq);
    }
    assert_eq!(seen, vec![0, 1, 2]);
}

fn cell() -> CellIdentity {
    CellIdentity {
        name: "test-cell".into(),
        fingerprint: 0x1234,
    }
}

#[test]
fn a_process_of_another_cell_is_refused_with_both_cells_named() {
    let ns = namespace("other-cell");
    let _plant = Ports::open(&ns, Role::Plant, &cell(), false, false).unwrap();
    let other = CellIdentity {
        name: "planar-three-link".into(),
        fingerprint: 0xbeef,
    };
    let err = match Ports::open(&ns, Role::Controller, &other, false, false) {
        Ok(_) => panic!("a controller of another cell opened the namespace"),
        Err(e) => e,
    };
    match &err {
        nerve_ipc::OpenError::OtherCell { ours, theirs, .. } => {
            assert_eq!(ours, &other);
            assert_eq!(theirs.as_ref(), Some(&cell()));
        }
        e => panic!("{e}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("test-cell") && text.contains("planar-three-link"),
        "{text}"
    );
    // The same cell opens it.
    assert!(Ports::open(&ns, Role::Controller, &cell(), false, false).is_ok());
}
