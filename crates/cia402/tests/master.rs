//! The master against simulated drives on the in-process bus, on simulated time.

mod common;

use std::time::Duration;

use common::*;
use nerve_can::{CanId, ErrorFrame, Frame, error_class};
use nerve_cia402::codec::{Heartbeat, Message, Nmt, NmtCommand, NmtState};
use nerve_cia402::factor::{SI_VELOCITY_RPM, UnitsMismatch};
use nerve_cia402::state::controlword;
use nerve_cia402::{
    AbortCode, Actuation, Address, CycleFault, DelayLine, DriveFaults, DriveState, EmcyFault,
    NodeSet, NodeState, PROBE_SYNCS, ParamsError, StartError, StartProgress, StaticMapping,
    UnitError,
};

fn cell(ids: &[u8]) -> Cell {
    Cell::new(
        master_params(ids),
        ids.iter().map(|&i| drive_config(i)).collect(),
    )
}

fn started(ids: &[u8]) -> Cell {
    let mut c = cell(ids);
    c.start().unwrap();
    c
}

#[test]
fn start_leaves_every_drive_switched_on_in_cst_and_the_first_torque_enables_it() {
    let mut c = cell(&[1, 2, 3]);
    c.start().unwrap();
    assert!(c.master.is_operational());
    for n in &c.nodes {
        let s = n.drive.status();
        assert_eq!(s.nmt, NodeState::Operational, "node {}", s.node);
        assert_eq!(s.state, DriveState::SwitchedOn, "held, producing no torque");
        assert_eq!(s.mode_display, 10);
    }
    assert_eq!(
        c.master.scaling(0).unwrap().rated_torque_mnm(),
        RATED_TORQUE_MNM
    );
    // The first tick measures the held arm; its torque enables operation at the next SYNC,
    // which the statusword of the SYNC after shows.
    let state = c.cycle(&[0.0; 3]).unwrap();
    assert_eq!(state.statusword.len(), 3);
    assert!(state.statusword.iter().all(|&sw| sw & 0x6F == 0x23));
    c.cycle(&[0.0; 3]).unwrap();
    let state = c.cycle(&[0.0; 3]).unwrap();
    assert!(state.statusword.iter().all(|&sw| sw & 0x6F == 0x27));
    for n in &c.nodes {
        let s = n.drive.status();
        assert_eq!(s.state, DriveState::OperationEnabled);
        assert_eq!(s.statusword & 0x1000, 0x1000, "bit 12: follows the command");
    }
}

/// The plant waits for its controller's first torque (up to the start timeout): the drives
/// stay switched on, the joints held, and go on hearing the master's heartbeat and SYNC
/// (drives watching SYNC quick-stop after their timeout without it).
#[test]
fn a_late_first_torque_finds_the_drives_switched_on_and_still_hearing_sync() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    for c in &mut configs {
        c.sync_timeout_ns = Some(5 * PERIOD.as_nanos() as u64);
    }
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    // Tick 0 measured, its torque not there yet.
    c.open_cycle();
    let first = c.master.end_cycle().unwrap().position.clone();
    // A controller 2.5 s late: pushed the joints would move; held, they do not.
    c.nodes[0].joint.velocity = 0.5;
    c.keep_alive_for(Duration::from_millis(2500));
    for n in &c.nodes {
        let s = n.drive.status();
        assert_eq!(s.state, DriveState::SwitchedOn, "node {}", s.node);
        assert_eq!(s.emergency, None, "node {}: SYNC monitoring fired", s.node);
        assert_eq!(n.joint.velocity, 0.0, "held by its brake");
    }
    // Then the torque: enabled, and every cycle complete.
    for _ in 0..20 {
        c.cycle(&[1.0, 1.0]).unwrap();
    }
    assert!(
        c.nodes
            .iter()
            .all(|n| n.drive.status().state == DriveState::OperationEnabled)
    );
    // The answers to the SYNCs between cycles were nobody's measurement or lateness.
    assert_eq!(c.master.late_and_stale_tpdos_of(0), (0, 0));
    assert!((first[0] - c.master.state().position[0]).abs() < 0.05);
}

/// The run ends right after the first torque: the drive is enabled by now though its
/// statusword (a SYNC behind) still says switched on. The disable takes it through
/// switched on (disable operation) before its voltage, never straight off (it would coast).
#[test]
fn a_disable_right_after_the_first_torque_disables_operation_first() {
    let mut c = started(&[1]);
    c.cycle(&[1.0]).unwrap(); // enable operation goes out with the torque
    let seen = c.cycle(&[1.0]).unwrap().statusword[0];
    assert_eq!(
        DriveState::from_statusword(seen),
        Some(DriveState::SwitchedOn)
    );
    assert_eq!(
        c.nodes[0].drive.status().state,
        DriveState::OperationEnabled
    );
    c.disable();
    let mut states = vec![DriveState::OperationEnabled];
    for _ in 0..6 {
        let _ = c.cycle(&[0.0]);
        let now = c.nodes[0].drive.status().state;
        if states.last() != Some(&now) {
            states.push(now);
        }
    }
    assert_eq!(
        states,
        [
            DriveState::OperationEnabled,
            DriveState::SwitchedOn,
            DriveState::SwitchOnDisabled
        ]
    );
}

/// An answer to a SYNC between cycles still owed when a cycle's SYNC goes out would come
/// in that cycle's window: the first TPDO of each kind is taken for it, never for the
/// cycle's measurement.
#[test]
fn an_answer_owed_to_a_sync_between_cycles_is_never_taken_for_the_next_cycles() {
    let mut c = started(&[1]);
    c.open_cycle();
    c.master.end_cycle().unwrap();
    c.keep_alive_for(Duration::from_millis(10));
    c.now_ns += c.period_ns();
    c.keep_alive_now(); // a SYNC, its answers not yet on the bus
    // The cycle's SYNC right behind it: both are answered inside the cycle's window.
    c.cycle(&[0.0]).unwrap();
    assert_eq!(c.master.late_and_stale_tpdos_of(0), (2, 0));

    // Once torque flows only cycles send SYNC (a drive moving by SYNC must not be moved
    // by another): the heartbeat goes on.
    let mut spy = c.bus.endpoint();
    c.keep_alive_for(Duration::from_millis(100));
    let (mut syncs, mut heartbeats) = (0, 0);
    while let Some(r) = nerve_can::CanBus::try_receive(&mut spy).unwrap() {
        match Message::decode(&r.frame) {
            Ok(Message::Sync(_)) => syncs += 1,
            Ok(Message::Heartbeat(h)) if h.node == node(127) => heartbeats += 1,
            _ => {}
        }
    }
    assert_eq!(syncs, 0);
    assert!(heartbeats > 0);
}

/// The first torque enables operation; a drive still switched on `operation_enable_timeout`
/// after it (its RPDOs never sent here) stops the cycle naming it, whatever the walk's own
/// (longer) `enable_timeout`.
#[test]
fn a_drive_not_enabled_within_the_operation_enable_timeout_of_the_first_torque_stops_the_cycle() {
    let mut params = master_params(&[1]);
    assert_eq!(params.operation_enable_timeout, Duration::from_millis(200));
    params.enable_timeout = Duration::from_secs(2);
    params.operation_enable_timeout = Duration::from_millis(20);
    params.max_unsent_cycles = 1_000;
    let mut c = Cell::new(params, vec![drive_config(1)]);
    c.start().unwrap();
    c.rpdos_refused = true;
    let mut cycles = 0;
    let fault = loop {
        match c.cycle(&[1.0]) {
            Ok(_) => cycles += 1,
            Err(f) => break f,
        }
        assert!(cycles < 100, "never stopped");
    };
    assert!(
        matches!(fault, CycleFault::NotEnabled { node: n, statusword, first: true } if n == node(1)
            && DriveState::from_statusword(statusword) == Some(DriveState::SwitchedOn)),
        "{fault:?}"
    );
    assert!(
        fault
            .to_string()
            .starts_with("drive 1: not in operation enabled within plant.cia402.operation_enable_ms of the first torque"),
        "{fault}"
    );
    // 20 ms at the cell's period, from the SYNC after the first torque.
    let expected = 20_000_000 / PERIOD.as_nanos() as i64 + 1;
    assert!((cycles as i64 - expected).abs() <= 1, "{cycles} cycles");
}

/// A drive whose brake takes its time: switched on for 40 ms after the first torque, then
/// enabled, within the 200 ms default; one that needs 300 ms is stopped at 200 naming it.
#[test]
fn a_slow_enable_runs_within_the_operation_enable_timeout_and_not_beyond() {
    let period_ms = PERIOD.as_secs_f64() * 1e3;
    for (delay_ms, fails) in [(40.0, false), (300.0, true)] {
        let mut config = drive_config(1);
        config.faults.enable_delay_ns = (delay_ms * 1e6) as u64;
        let mut c = Cell::new(master_params(&[1]), vec![config]);
        c.start().unwrap();
        let mut cycles = 0u32;
        let outcome = loop {
            match c.cycle(&[1.0]) {
                Ok(_) if c.nodes[0].drive.status().state == DriveState::OperationEnabled => {
                    break Ok(cycles);
                }
                Ok(_) => cycles += 1,
                Err(f) => break Err((cycles, f)),
            }
            assert!(cycles < 1000, "neither enabled nor stopped");
        };
        match (outcome, fails) {
            (Ok(waited), false) => {
                assert!(
                    (waited as f64 * period_ms - delay_ms).abs() <= 2.0 * period_ms,
                    "{waited}"
                );
                for _ in 0..20 {
                    c.cycle(&[1.0]).unwrap();
                }
            }
            (Err((waited, fault)), true) => {
                assert!(
                    matches!(fault, CycleFault::NotEnabled { first: true, .. }),
                    "{fault:?}"
                );
                assert!(
                    (waited as f64 * period_ms - 200.0).abs() <= 2.0 * period_ms,
                    "{waited}"
                );
            }
            (other, _) => panic!("{delay_ms} ms: {other:?}"),
        }
    }
}

#[test]
fn a_late_boot_up_during_set_up_restarts_that_drives_set_up() {
    let mut c = cell(&[1, 2]);
    let boot_up = Heartbeat {
        node: node(2),
        state: NmtState::BootUp,
    }
    .encode();
    // Reset sent, boot-ups in, the first SDO transfers under way.
    for _ in 0..5 {
        c.start_step().unwrap();
    }
    c.inject(boot_up);
    c.start().unwrap();
    assert!(c.master.is_operational());

    // A drive that keeps booting fails start.
    let mut c = cell(&[1, 2]);
    for _ in 0..5 {
        c.start_step().unwrap();
    }
    for _ in 0..3 {
        c.inject(boot_up);
    }
    assert_eq!(
        c.start(),
        Err(StartError::UnexpectedBootUp { node: node(2) })
    );
}

#[test]
fn each_enable_step_waits_for_the_previous_one_in_the_statusword() {
    let mut c = cell(&[1]);
    let mut spy = c.bus.endpoint();
    c.start().unwrap();
    // Start ends switched on; the first torque enables operation.
    c.cycle(&[0.0]).unwrap();
    c.cycle(&[0.0]).unwrap();
    // The controlwords the master sent to node 1 and the statuswords node 1 answered, in
    // bus order.
    let mut last_state = None;
    let mut commands = Vec::new();
    while let Some(r) = nerve_can::CanBus::try_receive(&mut spy).unwrap() {
        match Message::decode(&r.frame) {
            Ok(Message::Rpdo {
                number: 1, data, ..
            }) => {
                let cw = u16::from_le_bytes([data.as_slice()[0], data.as_slice()[1]]);
                if commands.last() != Some(&cw) {
                    commands.push(cw);
                    // A command is only given once the state it starts from is confirmed.
                    let expected = match cw {
                        controlword::SHUTDOWN => Some(DriveState::SwitchOnDisabled),
                        controlword::SWITCH_ON => Some(DriveState::ReadyToSwitchOn),
                        controlword::ENABLE_OPERATION => Some(DriveState::SwitchedOn),
                        _ => None,
                    };
                    assert_eq!(last_state, expected, "controlword {cw:#04x}");
                }
            }
            Ok(Message::Tpdo {
                number: 1, data, ..
            }) => {
                let sw = u16::from_le_bytes([data.as_slice()[0], data.as_slice()[1]]);
                last_state = DriveState::from_statusword(sw);
            }
            _ => {}
        }
    }
    assert_eq!(commands, [0x06, 0x07, 0x0F]);
}

#[test]
fn torques_reach_the_drives_one_period_later_quantised_to_per_mille() {
    let mut c = started(&[1, 2]);
    c.cycle(&[0.0, 0.0]).unwrap();
    let step = c.master.scaling(0).unwrap().torque_step_nm();
    assert_eq!(step, 0.25);
    let torques = [12.3, -4.56];
    c.cycle(&torques).unwrap();
    // Received after this SYNC, applied at the next one.
    assert_eq!(c.nodes[0].drive.actuation(), Actuation::Torque(0.0));
    let state = c.cycle(&[0.0, 0.0]).unwrap();
    assert_eq!(c.nodes[0].drive.actuation(), Actuation::Torque(12.25));
    assert_eq!(c.nodes[1].drive.actuation(), Actuation::Torque(-4.5));
    // The TPDOs of this SYNC still report the torque of the period before.
    assert_eq!(state.torque, [0.0, 0.0]);
    let state = c.cycle(&[0.0, 0.0]).unwrap();
    assert_eq!(state.torque, [12.25, -4.5]);
    for (j, n) in c.nodes.iter().enumerate() {
        let scaling = c.master.scaling(j).unwrap();
        assert!((state.position[j] - n.joint.position).abs() <= scaling.angle_step_rad() / 2.0);
        assert!((state.velocity[j] - n.joint.velocity).abs() <= scaling.angle_step_rad() / 2.0);
        assert!(n.joint.velocity != 0.0, "the joint moved");
    }
    assert_eq!(
        state.tpdo_latency_ns,
        Some(0),
        "simulated time stands still in a cycle"
    );
}

#[test]
fn a_drive_silent_from_power_on_fails_start_without_boot_up() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.silent_at_ns = Some(0);
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    let err = c.start().unwrap_err();
    assert_eq!(err, StartError::NoBootUp { node: node(2) });
    assert_eq!(
        err.to_string(),
        "drive 2: no boot-up within the boot timeout"
    );
}

#[test]
fn a_drive_going_silent_mid_run_is_reported_per_cycle_and_quick_stops_by_itself() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    // Silent 50 ms after power-on: start takes less in simulated time.
    configs[1].faults.silent_at_ns = Some(50_000_000);
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    assert!(c.now_ns < 50_000_000, "start took {} ns", c.now_ns);
    while c.now_ns < 50_000_000 {
        c.cycle(&[1.0, 1.0]).unwrap();
    }
    for _ in 0..20 {
        assert_eq!(
            c.cycle(&[1.0, 1.0]),
            Err(CycleFault::Missing({
                let mut s = NodeSet::default();
                s.insert(node(2));
                s
            }))
        );
    }
    // The plant's answer: quick stop to every drive. The other drive obeys.
    c.quick_stop();
    for _ in 0..200 {
        let _ = c.cycle(&[0.0, 0.0]);
    }
    assert_eq!(c.nodes[0].drive.status().state, DriveState::QuickStopActive);
    // The silent drive hears no master either: its heartbeat consumer fired and it
    // quick-stopped on its own.
    let silent = c.nodes[1].drive.status();
    assert!(silent.silent);
    assert_eq!(silent.state, DriveState::QuickStopActive);
    let fired = silent.heartbeat_consumer_fired_at_ns.unwrap();
    let consumer = c.master.params().drive_consumer_timeout.as_nanos() as u64;
    let heartbeat = c.master.params().heartbeat_period.as_nanos() as u64;
    assert!(
        fired >= 50_000_000 + consumer - heartbeat - c.period_ns(),
        "{fired}"
    );
    assert!(fired <= 50_000_000 + consumer + c.period_ns(), "{fired}");
    // at_rest needs every drive's answer; the silent one cannot confirm it.
    assert!(!c.master.at_rest());
}

#[test]
fn a_drive_that_is_not_the_one_the_cell_names_fails_the_start_before_it_is_enabled() {
    let mut params = master_params(&[1, 2]);
    let [vendor, product, _] = nerve_cia402::SIM_IDENTITY;
    for d in &mut params.drives {
        d.identity.vendor = Some(vendor);
        d.identity.product = Some(product);
    }
    params.drives[0].identity.serial = Some(1001);
    params.drives[1].identity.serial = Some(1002);
    // Wired the other way round.
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[0].identity[3] = 1002;
    configs[1].identity[3] = 1001;
    let mut c = Cell::new(params.clone(), configs.clone());
    let err = c.start().unwrap_err();
    assert_eq!(
        err.to_string(),
        "drive 1: serial number (0x1018:04) is 0x000003ea, the cell expects 0x000003e9: \
         another device on this node id (two drives swapped, or one replaced)"
    );
    for n in &c.nodes {
        assert_ne!(n.drive.status().state, DriveState::OperationEnabled);
    }
    // Another product.
    configs[0].identity = [vendor, product + 1, 1, 1001];
    configs[1].identity[3] = 1002;
    let mut c = Cell::new(params.clone(), configs.clone());
    assert!(
        matches!(
            c.start(),
            Err(StartError::Identity {
                what: "product code",
                sub: 2,
                ..
            })
        ),
        "{:?}",
        c.start()
    );
    // The right drives start.
    configs[0].identity = [vendor, product, 1, 1001];
    let mut c = Cell::new(params, configs);
    c.start().unwrap();
}

#[test]
fn a_warning_emcy_is_counted_and_cleared_and_stops_nothing() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.warning = Some(EmcyFault {
        at_ns: 30_000_000,
        code: 0x4310,
    });
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    while c.now_ns < 30_000_000 + nerve_cia402::WARNING_CLEARS_AFTER_NS / 2 {
        c.cycle(&[0.0, 0.0]).unwrap();
    }
    assert_eq!(c.master.emcy_warnings_of(1), (1, Some(0x4310), true));
    assert_eq!(c.master.emcy_warnings_of(0), (0, None, false));
    while c.now_ns < 40_000_000 + nerve_cia402::WARNING_CLEARS_AFTER_NS {
        c.cycle(&[0.0, 0.0]).unwrap();
    }
    // The drive's all-clear (0x0000).
    assert_eq!(c.master.emcy_warnings_of(1), (1, Some(0x4310), false));
    // Every warning code goes by; a fault code stops, fault bit or not.
    for code in [0x8110u16, 0x8120, 0x8140, 0x8240, 0xFF01, 0x4210] {
        c.inject(emcy_frame(2, code));
        c.cycle(&[0.0, 0.0]).unwrap();
    }
    assert_eq!(c.master.emcy_warnings_of(1).0, 7);
    for code in [0x2310u16, 0x8130, 0x3210, 0x5000] {
        let mut c = Cell::new(
            master_params(&[1, 2]),
            vec![drive_config(1), drive_config(2)],
        );
        c.start().unwrap();
        c.cycle(&[0.0, 0.0]).unwrap();
        c.inject(emcy_frame(2, code));
        assert!(
            matches!(c.cycle(&[0.0, 0.0]), Err(CycleFault::Emergency { code: k, .. }) if k == code),
            "{code:#06x}"
        );
    }
}

fn emcy_frame(id: u8, code: u16) -> Frame {
    nerve_cia402::codec::Emcy {
        node: node(id),
        code,
        register: 0x01,
        vendor: [0; 5],
    }
    .encode()
}

#[test]
fn an_emergency_is_reported_with_node_and_code_then_the_fault_in_the_statusword() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[0].faults.emcy = Some(EmcyFault {
        at_ns: 30_000_000,
        code: 0x2310,
    });
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    while c.now_ns < 30_000_000 {
        c.cycle(&[0.0, 0.0]).unwrap();
    }
    let err = c.cycle(&[0.0, 0.0]).unwrap_err();
    assert_eq!(
        err,
        CycleFault::Emergency {
            node: node(1),
            code: 0x2310,
            register: 0x03,
        }
    );
    assert_eq!(
        err.to_string(),
        "drive 1: emergency 0x2310 (error register 0x03)"
    );
    let err = c.cycle(&[0.0, 0.0]).unwrap_err();
    let CycleFault::DriveFault {
        node: n,
        statusword,
        emcy_code,
    } = err
    else {
        panic!("{err:?}")
    };
    assert_eq!((n, emcy_code), (node(1), Some(0x2310)));
    assert!(DriveState::from_statusword(statusword).is_some_and(DriveState::is_fault));
    assert!(err.to_string().contains("last emergency 0x2310"), "{err}");
}

#[test]
fn a_fault_seen_only_in_the_statusword_is_reported() {
    let mut configs = vec![drive_config(1)];
    configs[0].faults.emcy = Some(EmcyFault {
        at_ns: 30_000_000,
        code: 0x4310,
    });
    let mut c = Cell::new(master_params(&[1]), configs);
    // The EMCY frame gets lost on its way to the master.
    c.drop_to_master = |f| f.as_data().is_some_and(|d| d.id().raw() == 0x081);
    c.start().unwrap();
    while c.now_ns < 30_000_000 {
        c.cycle(&[0.0]).unwrap();
    }
    let faults: Vec<CycleFault> = (0..3).filter_map(|_| c.cycle(&[0.0]).err()).collect();
    assert!(
        faults.iter().any(|f| matches!(
            f,
            CycleFault::DriveFault {
                emcy_code: None,
                ..
            }
        )),
        "{faults:?}"
    );
    assert!(
        !faults
            .iter()
            .any(|f| matches!(f, CycleFault::Emergency { .. }))
    );
}

#[test]
fn a_drive_that_rejects_mode_10_fails_start_naming_node_object_and_abort_code() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.reject_mode_cst = true;
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    let err = c.start().unwrap_err();
    assert_eq!(
        err,
        StartError::SdoAbort {
            node: node(2),
            at: Address {
                index: 0x6060,
                sub: 0
            },
            write: true,
            code: AbortCode(0x0609_0030),
        }
    );
    assert_eq!(
        err.to_string(),
        "drive 2: SDO write of 0x6060:00 aborted: 0x06090030 (value range of parameter exceeded)"
    );
    // Nothing was enabled, nothing even left pre-operational.
    for n in &c.nodes {
        let s = n.drive.status();
        assert_eq!(s.state, DriveState::SwitchOnDisabled);
        assert_eq!(s.nmt, NodeState::PreOperational);
    }
    // The failure is latched.
    assert_eq!(c.start(), Err(err));
}

#[test]
fn sync_timing_objects_are_set_up_and_a_drive_left_expecting_a_sync_counter_takes_none() {
    // Drive 2 keeps 0x1019 = 16 stored: without the master's 0x1019 = 0 it would take every
    // SYNC (sent without a counter) for the wrong length, and answer none.
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.sync_counter_overflow = 16;
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    for n in &c.nodes {
        // 0x1006 = 1000 us, 0x1019 = 0, 0x60C2 = 1 x 10^-3 s.
        let (period_us, overflow, interpolation_s) = n.drive.sync_timing();
        assert_eq!((period_us, overflow), (1000, 0));
        assert!((interpolation_s - 1e-3).abs() < 1e-15, "{interpolation_s}");
    }
    c.cycle(&[1.0, -1.0]).unwrap();
}

#[test]
fn a_drive_that_declines_the_interpolation_period_starts_and_says_so() {
    // 1.25 ms is 125 x 10^-5 s in 0x60C2's form; the simulated drive takes 10^-3 and
    // 10^-4 only, and aborts the index with 0x06090030.
    let mut params = master_params(&[1]);
    params.cycle_period = Duration::from_micros(1250);
    let mut c = Cell::new(params, vec![drive_config(1)]);
    c.start().unwrap();
    let notes = c.master.start_notes();
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(
        notes[0].starts_with("drive 1: declined 0x60c2:02 (0x06090030")
            && notes[0].ends_with(": left as it has them"),
        "{notes:?}"
    );
    c.cycle(&[1.0]).unwrap();
}

#[test]
fn a_drive_monitoring_sync_quick_stops_when_the_syncs_stop() {
    // SYNC monitoring at 3 ms (CANopenNode's is 1.5 periods): the master doing nothing for
    // 5 ms raises EMCY 0x8100 and the quick stop the cell set as 0x6007's reaction.
    let mut d = drive_config(1);
    d.sync_timeout_ns = Some(3_000_000);
    let mut c = Cell::new(master_params(&[1]), vec![d]);
    c.start().unwrap();
    c.cycle(&[1.0]).unwrap();
    c.cycle(&[1.0]).unwrap();
    assert_eq!(
        c.nodes[0].drive.status().state,
        DriveState::OperationEnabled
    );
    c.idle(Duration::from_millis(5));
    assert_eq!(c.nodes[0].drive.status().state, DriveState::QuickStopActive);
    assert!(matches!(
        c.cycle(&[1.0]),
        Err(CycleFault::Emergency { code: 0x8100, .. }) | Err(CycleFault::NotEnabled { .. })
    ));
}

#[test]
fn a_drive_without_the_unit_objects_starts_and_its_note_says_what_went_unchecked() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.without_unit_objects = true;
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    assert_eq!(
        c.master.start_notes(),
        [
            "drive 2: has no polarity (0x607e), position encoder resolution (0x608f), gear \
          ratio (0x6091), feed constant (0x6092), SI unit position (0x60a8), SI unit velocity \
          (0x60a9), max torque (0x6072): not checked"
        ]
    );
    c.cycle(&[1.0, -1.0]).unwrap();
    c.cycle(&[1.0, -1.0]).unwrap();
    assert_eq!(c.nodes[1].drive.actuation(), Actuation::Torque(-1.0));
}

#[test]
fn a_drive_with_fewer_pdos_starts_and_its_missing_ones_are_noted() {
    for pdos in [2, 3] {
        let mut configs = vec![drive_config(1), drive_config(2)];
        configs[0].faults.pdos = Some(pdos);
        let mut c = Cell::new(master_params(&[1, 2]), configs);
        c.start().unwrap();
        let notes = c.master.start_notes();
        // Disabled in order, the RPDOs 2-4, then the TPDOs 3-4.
        let missing: Vec<String> = (pdos..4)
            .map(|n| 0x1400 + u16::from(n))
            .chain((pdos..4).map(|n| 0x1800 + u16::from(n)))
            .map(|index| Address { index, sub: 1 }.to_string())
            .collect();
        assert_eq!(
            notes,
            [format!(
                "drive 1: has no {} (PDOs the cell does not use)",
                missing.join(", ")
            )],
            "{pdos} PDOs"
        );
        let state = c.cycle(&[1.0, -1.0]).unwrap();
        assert_eq!(state.statusword.len(), 2);
    }
}

/// nerve's simulated drive's EDS without the sections of `indices`.
fn sim_eds_without(indices: &[u16]) -> nerve_cia402::eds::Eds {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/drives/nerve-drive-sim.eds"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut kept = String::new();
    let mut skipping = false;
    for line in text.lines() {
        if let Some(name) = line.strip_prefix('[') {
            skipping = indices
                .iter()
                .any(|i| name.to_ascii_uppercase().starts_with(&format!("{i:04X}")));
        }
        let listed = indices
            .iter()
            .any(|i| line.ends_with(&format!("=0x{i:04X}")));
        if !skipping && !listed {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    // The object lists are counted: renumber them.
    nerve_cia402::eds::Eds::parse(&renumber_lists(&kept)).unwrap()
}

fn renumber_lists(text: &str) -> String {
    let mut out = Vec::new();
    let mut n = 0;
    let mut count_at = None;
    for line in text.lines() {
        if line.starts_with('[') {
            if let Some(at) = count_at.take() {
                out[at] = format!("SupportedObjects={n}");
            }
            n = 0;
        }
        if line.starts_with("SupportedObjects=") {
            count_at = Some(out.len());
        } else if count_at.is_some() && line.contains("=0x") {
            n += 1;
            out.push(format!("{n}={}", line.split_once('=').unwrap().1));
            continue;
        }
        out.push(line.to_owned());
    }
    out.join("\n")
}

#[test]
fn with_an_eds_start_asks_a_drive_nothing_it_does_not_have() {
    // Two of each PDO, as the file says.
    let absent = [
        0x1402, 0x1403, 0x1602, 0x1603, 0x1802, 0x1803, 0x1A02, 0x1A03,
    ];
    let mut params = master_params(&[1, 2]);
    params.drives[0].eds = Some(sim_eds_without(&absent));
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[0].faults.pdos = Some(2);
    configs[1].faults.pdos = Some(2);
    let mut c = Cell::new(params, configs);
    c.start().unwrap();
    // Drive 2 (no EDS) was asked and answered "no object"; drive 1 was not asked.
    assert_eq!(
        c.master.start_notes(),
        ["drive 2: has no 0x1402:01, 0x1403:01, 0x1802:01, 0x1803:01 (PDOs the cell does not use)"]
    );
    c.cycle(&[1.0, -1.0]).unwrap();
}

#[test]
fn a_drive_whose_eds_has_no_synchronous_window_is_not_asked_and_the_start_says_so() {
    let mut params = master_params(&[1]);
    params.drives[0].eds = Some(sim_eds_without(&[0x1007]));
    let mut c = Cell::new(params, vec![drive_config(1)]);
    c.start().unwrap();
    assert_eq!(
        c.master.start_notes(),
        [
            "drive 1: has no synchronous window (0x1007:00): nothing keeps an answer later than \
          a period from looking current"
        ]
    );
    c.cycle(&[1.0]).unwrap();
}

fn is_tpdo2_of_node_2(f: &Frame) -> bool {
    matches!(
        nerve_cia402::codec::Message::decode(f),
        Ok(nerve_cia402::codec::Message::Tpdo { number: 2, node, .. }) if node.get() == 2
    )
}

#[test]
fn no_drive_is_enabled_before_every_joint_was_measured() {
    // Drive 2's velocity never reaches the master: the probe finds it unanswered.
    let mut c = Cell::new(
        master_params(&[1, 2]),
        vec![drive_config(1), drive_config(2)],
    );
    c.drop_to_master = is_tpdo2_of_node_2;
    let err = c.start().unwrap_err();
    assert_eq!(
        err,
        StartError::SyncUnanswered {
            node: node(2),
            answered: 0,
            probes: PROBE_SYNCS,
            timeout_ms: 20
        }
    );
    assert!(err.to_string().contains("no drive was enabled"), "{err}");
    for n in &c.nodes {
        assert_ne!(n.drive.status().state, DriveState::OperationEnabled);
    }

    // It stops answering after the probe, during the walk: its joint is never measured.
    let mut c = Cell::new(
        master_params(&[1, 2]),
        vec![drive_config(1), drive_config(2)],
    );
    let mut spy = c.bus.endpoint();
    let mut syncs = 0;
    let err = loop {
        match c.start_step() {
            Ok(StartProgress::Done) => panic!("started"),
            Ok(_) => {}
            Err(e) => break e,
        }
        while let Some(r) = nerve_can::CanBus::try_receive(&mut spy).unwrap() {
            syncs += usize::from(nerve_cia402::codec::is_sync(&r.frame));
        }
        if syncs >= usize::from(PROBE_SYNCS) {
            c.drop_to_master = is_tpdo2_of_node_2;
        }
    };
    assert!(
        matches!(err, StartError::NotMeasured { node, syncs } if node.get() == 2 && syncs > 100),
        "{err:?}"
    );
    for n in &c.nodes {
        assert_ne!(n.drive.status().state, DriveState::OperationEnabled);
    }
}

#[test]
fn the_probe_measures_each_drive_and_writes_the_synchronous_window() {
    let mut c = started(&[1, 2]);
    // The device names came by segmented uploads (15 bytes, three segments).
    assert_eq!(
        c.master.device_name_of(0),
        Some(nerve_cia402::SIM_DEVICE_NAME)
    );
    assert_eq!(c.master.device_name_of(1), Some("nerve drive-sim"));
    // On simulated time the drives answer at once; 0x1007 is nine tenths of the period.
    assert_eq!(c.master.sync_answer_of(0), Some((0, 0)));
    assert_eq!(c.master.sync_answer_of(1), Some((0, 0)));
    for n in &c.nodes {
        assert_eq!(n.drive.sync_window_ns(), Some(900_000));
    }
    c.cycle(&[0.0, 0.0]).unwrap();

    // A drive 0.4 ms late, within the period: measured and started; the loop counts its
    // answers late when they come after the plant's measurement window.
    let mut c = cell(&[1, 2]);
    c.late = Some((1, DelayLine::new(400_000)));
    c.start().unwrap();
    let (median, worst) = c.master.sync_answer_of(1).unwrap();
    assert!((400_000..=500_000).contains(&median), "{median}");
    assert!(worst >= median);
}

#[test]
fn a_drive_more_than_a_period_late_fails_the_start() {
    // 1.5 ms late: in the loop each TPDO would come in the next cycle, looking current.
    // The drive honours the synchronous window the master wrote (0.9 ms) and discards
    // them; the probe sees none.
    let mut c = cell(&[1, 2]);
    c.late = Some((1, DelayLine::new(1_500_000)));
    let err = c.start().unwrap_err();
    assert!(
        matches!(err, StartError::SyncUnanswered { node: n, answered: 0, .. } if n == node(2)),
        "{err:?}"
    );
    assert!(c.late.as_ref().unwrap().1.discarded >= 2 * u64::from(PROBE_SYNCS));
    for n in &c.nodes {
        assert_ne!(n.drive.status().state, DriveState::OperationEnabled);
    }

    // Without the window (a drive that has no 0x1007), the probe, one SYNC at a time,
    // measures it as it is and refuses it.
    let mut c = cell(&[1, 2]);
    c.late = Some((1, DelayLine::new(1_500_000)));
    c.late_honours_window = false;
    let err = c.start().unwrap_err();
    let StartError::SlowAnswers {
        node: n,
        median_us,
        window_us,
        answered,
        ..
    } = err
    else {
        panic!("{err:?}");
    };
    assert_eq!((n, window_us, answered), (node(2), 900, PROBE_SYNCS));
    assert!((1500..=1600).contains(&median_us), "{median_us}");
    assert!(
        err.to_string()
            .contains("after the 900 us of the period they may take"),
        "{err}"
    );
    for n in &c.nodes {
        assert_ne!(n.drive.status().state, DriveState::OperationEnabled);
    }
}

#[test]
fn the_pose_the_loop_starts_from_is_measured_during_the_walk() {
    let configs = vec![drive_config(1), drive_config(2)];
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.nodes[1].joint.position = 0.75;
    c.start().unwrap();
    // Before any cycle: the walk's measurement.
    let state = c.master.state();
    assert!((state.position[1] - 0.75).abs() < 1e-5, "{state:?}");
}

#[test]
fn a_drive_without_the_tpdos_the_cell_uses_fails_naming_the_object() {
    let mut configs = vec![drive_config(1)];
    configs[0].faults.pdos = Some(1);
    let mut c = Cell::new(master_params(&[1]), configs);
    let err = c.start().unwrap_err().to_string();
    assert_eq!(
        err,
        "drive 1: SDO write of 0x1801:01 aborted: 0x06020000 (object does not exist in the object dictionary)"
    );
}

#[test]
fn a_static_mapping_is_read_back_and_taken_when_it_is_the_cells() {
    let mut configs = vec![drive_config(1)];
    configs[0].faults.static_tpdo1 = Some(StaticMapping::AsTheCellNeeds);
    let mut c = Cell::new(master_params(&[1]), configs);
    c.start().unwrap();
    assert_eq!(
        c.master.start_notes(),
        ["drive 1: TPDO1 mapped static, as the cell needs"]
    );
    // It measures: the drive's torque comes back through its fixed TPDO1.
    for _ in 0..3 {
        c.cycle(&[2.0]).unwrap();
    }
    let state = c.cycle(&[2.0]).unwrap();
    assert!((state.torque[0] - 2.0).abs() < 0.05, "{:?}", state.torque);
}

#[test]
fn a_static_mapping_in_another_order_is_read_by_its_own_layout() {
    // Joint 1's TPDO1 is fixed to position, torque, statusword; joint 2's is nerve's own.
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[0].faults.static_tpdo1 = Some(StaticMapping::OtherOrder);
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    assert_eq!(
        c.master.start_notes(),
        ["drive 1: TPDO1 (in its own order) mapped static, as the cell needs"]
    );
    // Both joints measure the same thing from their different frames: a torque of 2 N m
    // moves the toy joints alike, and their statuswords say operation enabled.
    let mut state = c.cycle(&[2.0, 2.0]).unwrap().clone();
    for _ in 0..20 {
        state = c.cycle(&[2.0, 2.0]).unwrap().clone();
    }
    assert!((state.torque[0] - 2.0).abs() < 0.05, "{:?}", state.torque);
    assert_eq!(state.torque[0], state.torque[1]);
    assert!(state.position[0] > 0.0 && state.position[0] == state.position[1]);
    assert_eq!(state.statusword[0], state.statusword[1]);
    assert_eq!(
        DriveState::from_statusword(state.statusword[0]),
        Some(DriveState::OperationEnabled)
    );
    // Every frame of that drive was taken (none counted as of the wrong length).
    assert_eq!(c.master.unused_frames_of(0), 0);
}

#[test]
fn a_static_mapping_without_what_the_cell_needs_fails_naming_the_objects() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.static_tpdo1 = Some(StaticMapping::WithoutTorque);
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    let err = c.start().unwrap_err();
    assert_eq!(
        err.to_string(),
        "drive 2: TPDO1's mapping (0x1a00) is static (read only) and maps 0x6041:00 (16 bit), \
         0x6064:00 (32 bit); the cell needs 0x6041:00 (16 bit), 0x6064:00 (32 bit), 0x6077:00 \
         (16 bit), in any order"
    );
    for n in &c.nodes {
        assert_eq!(n.drive.status().state, DriveState::SwitchOnDisabled);
    }
}

#[test]
fn a_second_device_with_a_drives_node_id_fails_the_start_saying_so() {
    // Two devices answer as node 2: each SDO request is answered twice, the boot-ups come
    // together.
    let configs = vec![drive_config(1), drive_config(2), drive_config(2)];
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    let err = c.start().unwrap_err();
    let StartError::SecondDevice {
        node: n, evidence, ..
    } = &err
    else {
        panic!("{err}");
    };
    assert_eq!(*n, node(2));
    assert!(evidence.sdo_answered_twice >= 2, "{evidence:?}");
    let text = err.to_string();
    assert!(
        text.starts_with("drive 2: most likely a second device with node id 2 on the bus: "),
        "{text}"
    );
    assert!(text.contains("SDO answers came twice"), "{text}");
    // Nothing was enabled.
    for n in &c.nodes {
        assert_eq!(n.drive.status().state, DriveState::SwitchOnDisabled);
    }
}

#[test]
fn a_drive_in_fault_from_before_is_reset_at_start_and_one_that_stays_fails_naming_its_code() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.boot_fault = Some(0x2310);
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    assert_eq!(
        c.master.start_notes(),
        ["drive 2: came to the start in fault (error code 0x2310), reset by 1 fault reset(s)"]
    );
    c.cycle(&[1.0, 1.0]).unwrap();
    c.cycle(&[1.0, 1.0]).unwrap();
    assert_eq!(
        c.nodes[1].drive.status().state,
        DriveState::OperationEnabled
    );

    let mut configs = vec![drive_config(1)];
    configs[0].faults.boot_fault = Some(0x2310);
    configs[0].faults.fault_reset_refused = true;
    let mut c = Cell::new(master_params(&[1]), configs);
    let err = c.start().unwrap_err().to_string();
    assert!(
        err.starts_with(
            "drive 1: in fault from before the start, and still after 3 fault resets (statusword"
        ) && err.ends_with(", error code 0x2310)"),
        "{err}"
    );
    assert_eq!(c.nodes[0].drive.status().state, DriveState::Fault);
}

#[test]
fn the_stop_reactions_are_written_when_the_cell_states_them_and_reported_when_not() {
    // Drive 1: the cell states both; drive 2: the drive's own, read and reported.
    let mut params = master_params(&[1, 2]);
    params.drives[1].quick_stop_option = None;
    params.drives[1].fault_reaction_option = None;
    params.drives[1].quick_stop_deceleration_rad_s2 = None;
    let mut c = Cell::new(params, vec![drive_config(1), drive_config(2)]);
    c.start().unwrap();
    let s = c.nodes[0].drive.status();
    assert_eq!((s.quick_stop_option, s.fault_reaction_option), (6, 2));
    // The ramp in increments/s^2 at the motor: 20 rad/s^2 x gear 100 x 2^17 / 2 pi.
    let ramp = c.nodes[0].drive.quick_stop_deceleration_rad_s2().unwrap();
    assert!((ramp - BRAKE).abs() < 1e-6, "{ramp}");
    assert_eq!(c.nodes[1].drive.quick_stop_deceleration_rad_s2(), None);
    assert_eq!(
        c.master.start_notes(),
        [
            "drive 2: on a quick stop its own reaction 0x605a:00 = 2 (slow down on the quick stop \
          ramp, then switch on disabled); on a fault its own reaction 0x605e:00 = 0 (disable \
          drive function, the motor free to rotate); its own quick stop ramp 0x6085:00 = 0 \
          increments/s^2 (0.000 rad/s^2 at the joint)"
        ]
    );
    // A ramp that does not fit 0x6085 is refused with the parameters.
    let mut params = master_params(&[1]);
    params.drives[0].quick_stop_deceleration_rad_s2 = Some(-1.0);
    assert!(matches!(
        nerve_cia402::Master::new(params).err(),
        Some(ParamsError::QuickStopDeceleration { .. })
    ));
    // A code the drive does not take fails the start naming it.
    let mut params = master_params(&[1]);
    params.drives[0].quick_stop_option = Some(9);
    let mut c = Cell::new(params, vec![drive_config(1)]);
    assert_eq!(
        c.start().unwrap_err().to_string(),
        "drive 1: SDO write of 0x605a:00 aborted: 0x06090030 (value range of parameter exceeded)"
    );
}

#[test]
fn a_device_that_is_not_402_fails_start() {
    let mut configs = vec![drive_config(1)];
    configs[0].device_type = 0x0000_0191;
    let mut c = Cell::new(master_params(&[1]), configs);
    let err = c.start().unwrap_err();
    assert_eq!(
        err,
        StartError::NotCia402 {
            node: node(1),
            device_type: 0x191
        }
    );
    assert_eq!(
        err.to_string(),
        "drive 1: device type 0x00000191 (0x1000) is profile 401, not a CiA 402 drive"
    );
}

#[test]
fn a_wrong_rated_torque_or_a_torque_limit_beyond_i16_fails_start() {
    let mut params = master_params(&[1]);
    params.drives[0].expected_rated_torque_mnm = Some(3000);
    let mut c = Cell::new(params, vec![drive_config(1)]);
    assert_eq!(
        c.start(),
        Err(StartError::RatedTorqueMismatch {
            node: node(1),
            expected: 3000,
            actual: RATED_TORQUE_MNM
        })
    );

    let mut params = master_params(&[1]);
    params.drives[0].torque_limit_nm = Some(9000.0);
    let mut c = Cell::new(params, vec![drive_config(1)]);
    let err = c.start().unwrap_err();
    assert!(
        matches!(
            err,
            StartError::Units {
                error: UnitError::TorqueLimitDoesNotFit { .. },
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn sdo_timeouts_name_node_and_object() {
    let mut c = cell(&[1]);
    // The drive answers the reset with its boot-up, then its SDO answers are lost.
    c.drop_to_master = |f| f.as_data().is_some_and(|d| d.id().raw() == 0x581);
    let err = c.start().unwrap_err();
    assert_eq!(
        err,
        StartError::SdoTimeout {
            node: node(1),
            at: Address {
                index: 0x1000,
                sub: 0
            },
            write: false,
        }
    );
    assert_eq!(err.to_string(), "drive 1: SDO read of 0x1000:00 timed out");
}

#[test]
fn when_the_master_goes_silent_each_drive_quick_stops_within_its_consumer_time() {
    let mut c = started(&[1, 2]);
    for _ in 0..50 {
        c.cycle(&[20.0, -20.0]).unwrap();
    }
    let gone_at = c.now_ns;
    c.master_alive = false;
    c.idle(Duration::from_millis(800));
    let consumer = c.master.params().drive_consumer_timeout.as_nanos() as u64;
    let heartbeat = c.master.params().heartbeat_period.as_nanos() as u64;
    for n in &c.nodes {
        let s = n.drive.status();
        assert_eq!(s.state, DriveState::QuickStopActive, "node {}", s.node);
        let fired = s.heartbeat_consumer_fired_at_ns.unwrap();
        // The last heartbeat came at most one heartbeat period before the master went.
        assert!(fired > gone_at, "node {}", s.node);
        assert!(
            fired <= gone_at + consumer + 1_000_000,
            "node {}: fired {} ms after the master went, consumer time {} ms",
            s.node,
            (fired - gone_at) / 1_000_000,
            consumer / 1_000_000
        );
        // And not before the consumer time after the last heartbeat it heard.
        assert!(fired >= gone_at + consumer - heartbeat - c.period_ns());
        assert_eq!(n.drive.actuation(), Actuation::Brake);
        assert_eq!(n.joint.velocity, 0.0, "braked to standstill");
    }
    // A master that comes back finds its drives no longer enabled.
    c.master_alive = true;
    let err = c.cycle(&[0.0, 0.0]).unwrap_err();
    assert!(
        matches!(err, CycleFault::NotEnabled { node: n, statusword, first: false } if n == node(1)
            && DriveState::from_statusword(statusword) == Some(DriveState::QuickStopActive)),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        "drive 1: no longer in operation enabled (statusword 0x0217: quick stop active)"
    );
}

#[test]
fn quick_stop_brings_the_arm_to_rest_and_disable_switches_the_drives_off() {
    let mut c = started(&[1, 2]);
    for _ in 0..100 {
        c.cycle(&[30.0, -30.0]).unwrap();
    }
    assert!(!c.master.at_rest());
    c.quick_stop();
    let mut cycles = 0;
    while !c.master.at_rest() {
        // The controller's torques are ignored once stopping.
        c.cycle(&[30.0, -30.0]).unwrap();
        cycles += 1;
        assert!(cycles < 1000, "not at rest after {cycles} cycles");
    }
    for n in &c.nodes {
        assert_eq!(n.drive.status().state, DriveState::QuickStopActive);
        assert!(n.joint.velocity.abs() <= c.master.params().rest_velocity_rad_s);
    }
    c.disable();
    for _ in 0..3 {
        c.cycle(&[0.0, 0.0]).unwrap();
    }
    assert!(c.master.is_disabled());
    assert!(c.master.at_rest());
}

#[test]
fn dropped_tpdos_are_each_one_miss_of_that_drive() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[0].faults = DriveFaults {
        tpdo_drop_fraction: 0.3,
        drop_seed: 7,
        ..Default::default()
    };
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    let dropped_at_start = c.nodes[0].drive.status().tpdos_dropped;
    let mut misses = 0;
    for _ in 0..500 {
        match c.cycle(&[0.0, 0.0]) {
            Ok(_) => {}
            Err(CycleFault::Missing(set)) => {
                assert!(set.contains(node(1)) && !set.contains(node(2)) && set.len() == 1);
                misses += 1;
            }
            Err(other) => panic!("{other:?}"),
        }
    }
    let dropped = c.nodes[0].drive.status().tpdos_dropped - dropped_at_start;
    assert_eq!(misses, dropped);
    assert!((100..200).contains(&misses), "{misses} of 500 at 30 %");
}

#[test]
fn error_frames_short_of_bus_off_are_counted_by_class_and_stop_nothing() {
    use nerve_can::controller_status as cs;
    let mut c = started(&[1]);
    c.cycle(&[0.0]).unwrap();
    let frame = |class: u32, status: u8| {
        let mut data = [0; 8];
        data[1] = status;
        Frame::Error(ErrorFrame::new(class, data).unwrap())
    };
    for f in [
        frame(error_class::CONTROLLER, cs::TX_PASSIVE),
        frame(error_class::CONTROLLER, cs::RX_PASSIVE),
        frame(error_class::CONTROLLER, cs::TX_WARNING),
        frame(error_class::LOST_ARBITRATION, 0),
        frame(error_class::RESTARTED, 0),
        frame(error_class::PROTOCOL, 0),
    ] {
        c.inject(f);
        c.cycle(&[0.0]).unwrap();
    }
    let by_kind: std::collections::BTreeMap<_, _> =
        c.master.unused_frames().by_kind().into_iter().collect();
    assert_eq!(by_kind["error_passive"], 2);
    assert_eq!(by_kind["error_warning"], 1);
    assert_eq!(by_kind["lost_arbitration"], 1);
    assert_eq!(by_kind["bus_restarted"], 1);
    assert_eq!(by_kind["error_frames"], 1);
    // Bus off stops it.
    c.inject(frame(error_class::BUS_OFF, 0));
    assert!(matches!(c.cycle(&[0.0]), Err(CycleFault::Bus(_))));
}

#[test]
fn bus_off_is_reported() {
    let mut c = started(&[1]);
    c.cycle(&[0.0]).unwrap();
    let bus_off = ErrorFrame::new(error_class::BUS_OFF, [0; 8]).unwrap();
    c.inject(Frame::Error(bus_off));
    let err = c.cycle(&[0.0]).unwrap_err();
    assert_eq!(err, CycleFault::Bus(bus_off));
    assert_eq!(err.to_string(), "CAN bus error: bus off");
}

#[test]
fn a_drive_that_resets_during_the_run_is_reported() {
    let mut c = started(&[1, 2]);
    c.cycle(&[0.0, 0.0]).unwrap();
    c.inject(
        Nmt {
            command: NmtCommand::ResetNode,
            node: Some(node(2)),
        }
        .encode(),
    );
    assert_eq!(
        c.cycle(&[0.0, 0.0]),
        Err(CycleFault::NodeState {
            node: node(2),
            state: NmtState::BootUp
        })
    );
    // From then on it is missing (no PDOs in pre-operational).
    assert!(matches!(c.cycle(&[0.0, 0.0]), Err(CycleFault::Missing(_))));
}

#[test]
fn frames_from_strangers_and_garbage_are_ignored() {
    let mut c = started(&[1]);
    let before = c.master.unused_frames();
    assert_eq!(before.total(), 0, "a start uses every frame: {before:?}");
    c.inject(Frame::data(CanId::standard(0x123).unwrap(), &[1, 2, 3]).unwrap());
    c.inject(Frame::data(CanId::standard(0x181).unwrap(), &[1]).unwrap());
    c.inject(Frame::data(CanId::extended(0x181).unwrap(), &[0; 8]).unwrap());
    c.cycle(&[0.0]).unwrap();
    // Each counted as what it is: 0x123 at an id the predefined connection set gives
    // nobody, 0x181 of one byte a short TPDO1 of drive 1, the extended frame no CANopen.
    let u = c.master.unused_frames();
    assert_eq!(
        (u.unknown_node, u.tpdo_length, u.not_canopen),
        (1, 1, 1),
        "{u:?}"
    );
    assert_eq!(u.total(), 3, "{u:?}");
    assert_eq!(c.master.unused_frames_of(0), 1);
}

#[test]
fn a_tpdo_after_its_cycle_is_late_and_never_taken_and_a_second_in_a_cycle_is_stale() {
    let mut c = started(&[1, 2]);
    c.cycle(&[0.0, 0.0]).unwrap();
    // Drive 2's TPDOs after the cycle's measurement ended: they answered that SYNC, late.
    let tpdo1 = |node: u16, position: u8| {
        Frame::data(
            CanId::standard(0x180 + node).unwrap(),
            &[0x27, 0x16, position, 0, 0, 0, 0, 0],
        )
        .unwrap()
    };
    c.inject(tpdo1(2, 0x55));
    c.inject(Frame::data(CanId::standard(0x282).unwrap(), &[0; 4]).unwrap());
    assert_eq!(c.master.late_and_stale_tpdos_of(1), (2, 0));
    assert_eq!(c.master.late_and_stale_tpdos_of(0), (0, 0));
    // The next cycle takes only what answers its own SYNC: not the late position.
    let state = c.cycle(&[0.0, 0.0]).unwrap();
    let scaling = c.master.scaling(1).unwrap();
    assert_ne!(state.position[1], scaling.increments_to_angle(0x55));
    // A second TPDO1 of drive 1 inside a cycle: the first answered an earlier SYNC.
    c.open_cycle();
    c.inject(tpdo1(1, 0x66));
    let state = c.master.end_cycle().unwrap().clone();
    assert_eq!(c.master.late_and_stale_tpdos_of(0), (0, 1));
    let scaling = c.master.scaling(0).unwrap();
    assert_eq!(state.position[0], scaling.increments_to_angle(0x66));
}

#[test]
fn every_kind_of_noise_is_counted_as_its_kind_and_the_cycle_goes_on() {
    let mut c = started(&[1, 2]);
    let mut noise = nerve_cia402::noise::Noise::new(&[node(1), node(2)]);
    let mut sent = std::collections::BTreeMap::new();
    let mut of_drive = [0u64; 2];
    for _ in 0..10 {
        for _ in 0..7 {
            let f = noise.next_frame();
            *sent.entry(f.kind).or_insert(0u64) += 1;
            if let Some(d) = f.drive {
                of_drive[d] += 1;
            }
            c.inject(f.frame);
        }
        c.cycle(&[1.0, -1.0]).unwrap();
    }
    let counted: std::collections::BTreeMap<&str, u64> = c
        .master
        .unused_frames()
        .by_kind()
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .collect();
    assert_eq!(counted, sent);
    assert_eq!(
        [c.master.unused_frames_of(0), c.master.unused_frames_of(1)],
        of_drive
    );
    assert!(c.master.is_operational());
}

#[test]
fn invalid_parameters_are_refused() {
    let err = |params| nerve_cia402::Master::new(params).err().unwrap();
    assert_eq!(err(master_params(&[])), ParamsError::NoDrives);
    assert_eq!(
        err(master_params(&[1, 1])),
        ParamsError::DuplicateNode(node(1))
    );
    assert_eq!(
        err(master_params(&[127])),
        ParamsError::MasterNodeIsADrive(node(127))
    );
    let mut p = master_params(&[1]);
    p.drive_consumer_timeout = p.heartbeat_period;
    assert!(matches!(err(p), ParamsError::ConsumerTimeout { .. }));
    let mut p = master_params(&[1]);
    p.drives[0].geometry.gear_ratio = -1.0;
    assert_eq!(
        err(p).to_string(),
        "drive 1: gear ratio -1 must be finite and positive"
    );
    let mut p = master_params(&[1]);
    p.cycle_period = Duration::ZERO;
    assert!(matches!(err(p), ParamsError::CyclePeriod(_)));
    let mut p = master_params(&[1]);
    p.sync_window = p.cycle_period * 2;
    assert_eq!(
        err(p).to_string(),
        "the synchronous window 2ms must be within the cycle period 1ms"
    );
}

#[test]
fn commands_are_checked() {
    let mut c = cell(&[1, 2]);
    let mut tx = Vec::new();
    assert_eq!(
        c.master.command(&[0.0, 0.0], &mut tx),
        Err(nerve_cia402::CommandError::NotStarted)
    );
    c.start().unwrap();
    assert_eq!(
        c.master.command(&[0.0], &mut tx),
        Err(nerve_cia402::CommandError::WrongLength {
            expected: 2,
            got: 1
        })
    );
    assert_eq!(
        c.master.command(&[0.0, f64::NAN], &mut tx),
        Err(nerve_cia402::CommandError::NotFinite { joint: 1 })
    );
    assert!(tx.is_empty(), "nothing is sent for a refused command");
}

#[test]
fn a_drive_that_stops_following_the_torque_fails_the_cycle_naming_it() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.ignore_at_ns = Some(50_000_000);
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    while c.now_ns < 50_000_000 {
        c.cycle(&[1.0, 1.0]).unwrap();
    }
    let before = c.master.status_bits_of(1);
    assert!(before.follows_reported && before.cycles > 0, "{before:?}");
    // Still in operation enabled, bit 12 clear: every cycle says so.
    for _ in 0..5 {
        match c.cycle(&[1.0, 1.0]) {
            Err(CycleFault::NotFollowing {
                node: n,
                statusword,
            }) => {
                assert_eq!(n, node(2));
                assert_eq!(
                    DriveState::from_statusword(statusword),
                    Some(DriveState::OperationEnabled)
                );
                assert_eq!(statusword & (1 << 12), 0);
            }
            other => panic!("{other:?}"),
        }
    }
    let other = c.master.status_bits_of(0);
    assert_eq!(
        (other.warning, other.not_remote, other.internal_limit),
        (0, 0, 0),
        "{other:?}"
    );
    assert!(other.follows_reported);
}

#[test]
fn a_drive_that_never_reports_following_is_not_judged_by_it() {
    // Bit 12 is never set (many drives leave it 0 in CST): counted, reported, not a fault.
    let mut configs = vec![drive_config(1)];
    configs[0].faults.ignore_at_ns = Some(0);
    let mut c = Cell::new(master_params(&[1]), configs);
    c.start().unwrap();
    for _ in 0..52 {
        c.cycle(&[0.5]).unwrap();
    }
    let bits = c.master.status_bits_of(0);
    assert!(!bits.follows_reported && bits.cycles >= 50, "{bits:?}");
}

#[test]
fn torque_commands_that_cannot_be_sent_fail_the_cycle_after_the_missed_cycle_budget() {
    let mut params = master_params(&[1, 2]);
    params.max_unsent_cycles = 5;
    let mut c = Cell::new(params, vec![drive_config(1), drive_config(2)]);
    c.start().unwrap();
    for _ in 0..10 {
        c.cycle(&[1.0, 1.0]).unwrap();
    }
    // ENOBUFS for four cycles, then the queue drains: nothing to stop for.
    c.rpdos_refused = true;
    for _ in 0..4 {
        c.cycle(&[1.0, 1.0]).unwrap();
    }
    c.rpdos_refused = false;
    for _ in 0..3 {
        c.cycle(&[1.0, 1.0]).unwrap();
    }
    // Five in a row: the next cycle says so, and every one after until one goes out.
    c.rpdos_refused = true;
    let results: Vec<_> = (0..8).map(|_| c.cycle(&[1.0, 1.0])).collect();
    assert!(results[..5].iter().all(Result::is_ok), "{results:?}");
    for r in &results[5..] {
        assert!(
            matches!(r, Err(CycleFault::Unsent { cycles }) if *cycles >= 5),
            "{results:?}"
        );
    }
    c.rpdos_refused = false;
    let _ = c.cycle(&[1.0, 1.0]);
    c.cycle(&[1.0, 1.0]).unwrap();

    // The plant's answer to the fault, a quick stop: its rounds count the same way, and
    // the first that goes out ends the fault (it once stood for as long as the stop).
    c.rpdos_refused = true;
    let results: Vec<_> = (0..6).map(|_| c.cycle(&[1.0, 1.0])).collect();
    assert!(
        matches!(results[5], Err(CycleFault::Unsent { .. })),
        "{results:?}"
    );
    c.quick_stop();
    for _ in 0..3 {
        assert!(matches!(
            c.cycle(&[1.0, 1.0]),
            Err(CycleFault::Unsent { .. })
        ));
    }
    c.rpdos_refused = false;
    let _ = c.cycle(&[1.0, 1.0]);
    for _ in 0..3 {
        c.cycle(&[1.0, 1.0]).unwrap();
    }
    assert!(
        c.nodes
            .iter()
            .all(|n| n.drive.status().state != DriveState::OperationEnabled)
    );
}

#[test]
fn a_busy_drive_is_asked_again_with_a_back_off_and_one_that_stays_busy_fails_saying_so() {
    // Busy for its first four SDO requests (0x08000022, present device state): the same
    // request again after 10, 20, 40, 80 ms, and the start goes on.
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.busy_sdo_answers = 4;
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    c.start().unwrap();
    assert!(
        c.now_ns >= 150_000_000,
        "the back-offs took {} ns",
        c.now_ns
    );
    c.cycle(&[0.0, 0.0]).unwrap();
    let notes = c.master.start_notes();
    assert!(
        notes
            .iter()
            .any(|n| n.starts_with("drive 2") && n.contains("answered 4 SDO request(s) busy")),
        "{notes:?}"
    );

    // Busy beyond the retries: the start fails naming the object, the tries and the code.
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.busy_sdo_answers = 100;
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    let err = c.start().unwrap_err();
    assert!(
        matches!(err, StartError::SdoBusy { node: n, tries: 6, code, .. }
            if n == node(2) && code == AbortCode::DEVICE_STATE),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.starts_with("drive 2: SDO ")
            && text.contains("aborted 6 times, 10 to 160 ms apart: 0x08000022"),
        "{text}"
    );
}

#[test]
fn units_and_polarity_are_read_from_the_drive_and_a_mismatch_fails_the_start() {
    // Polarity: a drive that reports positions inverted would turn the loop's feedback
    // positive.
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.polarity = 0x80;
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    let err = c.start().unwrap_err();
    assert_eq!(
        err.to_string(),
        "drive 2: polarity (0x607E) is 0x80, position inverted: the drive reports them \
         inverted, and the cell's `direction` is nerve's only sign; set 0x607E to 0 in the drive"
    );
    for n in &c.nodes {
        assert_ne!(n.drive.status().state, DriveState::OperationEnabled);
    }

    // Encoder resolution: the drive measures with 2^16 increments per motor revolution,
    // the cell declares 2^17 (every angle would be off by two).
    let mut configs = vec![drive_config(1)];
    configs[0].faults.encoder_increments = Some(1 << 16);
    let mut c = Cell::new(master_params(&[1]), configs);
    assert_eq!(
        c.start().unwrap_err(),
        StartError::DriveUnits {
            node: node(1),
            mismatch: UnitsMismatch::EncoderResolution {
                increments: 1 << 16,
                revolutions: 1,
                expected: 1 << 17
            }
        }
    );

    // Velocity in rev/min (0x60A9), as many drives ship: every velocity would be read as
    // increments/s, 2^17 / 60 times too small.
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.velocity_unit = Some(SI_VELOCITY_RPM);
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    assert_eq!(
        c.start().unwrap_err().to_string(),
        "drive 2: SI unit velocity (0x60A9) is rev/min (0x00b44700): the cell reads velocity \
         actual (0x606C) in increments/s (0x00b50300)"
    );
    for n in &c.nodes {
        assert_ne!(n.drive.status().state, DriveState::OperationEnabled);
    }

    // A gear of the drive's own (0x6091 = 100:1, the feed one motor revolution): positions
    // in hundreds of increments, every angle 100 times too small.
    let mut configs = vec![drive_config(1)];
    configs[0].faults.gear = Some(100);
    let mut c = Cell::new(master_params(&[1]), configs);
    assert!(matches!(
        c.start().unwrap_err(),
        StartError::DriveUnits {
            mismatch: UnitsMismatch::PositionFactor {
                numerator: 100,
                denominator: 1,
                ..
            },
            ..
        }
    ));

    // Max torque: the cell's 300 N m limit is 1200 per mille of 2.5 N m x gear 100; a drive
    // left at 1000 would clip it.
    let mut configs = vec![drive_config(1)];
    configs[0].faults.max_torque_per_mille = Some(1000);
    let mut c = Cell::new(master_params(&[1]), configs);
    let err = c.start().unwrap_err();
    assert_eq!(
        err.to_string(),
        "drive 1: max torque (0x6072) is 1000 per mille of the rated torque, and the cell's \
         torque limit 300 N m is 1200 per mille: the drive would clip it silently"
    );
    // At 1200 it starts, and clips nothing the cell sends.
    let mut configs = vec![drive_config(1)];
    configs[0].faults.max_torque_per_mille = Some(1200);
    let mut c = Cell::new(master_params(&[1]), configs);
    c.start().unwrap();
    c.cycle(&[300.0]).unwrap();
    c.cycle(&[0.0]).unwrap();
    assert_eq!(c.nodes[0].drive.actuation(), Actuation::Torque(300.0));
}

#[test]
fn a_drive_without_a_heartbeat_consumer_is_watched_by_node_guarding() {
    let mut configs = vec![drive_config(1), drive_config(2)];
    configs[1].faults.guarding_only = true;
    let mut c = Cell::new(master_params(&[1, 2]), configs);
    let mut spy = c.bus.endpoint();
    c.start().unwrap();
    // Guarded every heartbeat period (20 ms), its life time the consumer's 100 ms.
    assert_eq!(
        c.master.start_notes(),
        [
            "drive 2: has no heartbeat consumer (0x1016:01): watches the master by node guarding \
          (0x100c:00 = 20 ms, 0x100d:00 = 5)"
        ]
    );
    while nerve_can::CanBus::try_receive(&mut spy).unwrap().is_some() {}
    // 200 ms: ten guard requests to drive 2 (and none to drive 1), each answered with the
    // toggle alternating; no answer counted as an unused frame.
    let mut requests = [0; 2];
    for _ in 0..200 {
        c.cycle(&[0.0, 0.0]).unwrap();
        while let Some(r) = nerve_can::CanBus::try_receive(&mut spy).unwrap() {
            if let Frame::Remote(f) = r.frame {
                match f.id().raw() {
                    0x701 => requests[0] += 1,
                    0x702 => requests[1] += 1,
                    _ => {}
                }
            }
        }
    }
    assert_eq!(requests[0], 0);
    assert!((9..=11).contains(&requests[1]), "{requests:?}");
    let (answers, toggle_errors) = c.master.guarding_of(1).unwrap();
    assert!(answers >= 9, "{answers}");
    assert_eq!(toggle_errors, 0);
    assert_eq!(c.master.guarding_of(0), None);
    assert_eq!(c.master.unused_frames_of(1), 0);
    // The master goes silent: past its node life time the drive quick-stops by itself.
    c.master_alive = false;
    c.idle(Duration::from_millis(300));
    let s = c.nodes[1].drive.status();
    assert_eq!(s.state, DriveState::QuickStopActive);
    assert!(s.heartbeat_consumer_fired_at_ns.is_some());
}
