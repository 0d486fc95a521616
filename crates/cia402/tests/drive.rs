//! The simulated drive's SDO server, PDO rules, state machine and reactions, frame by frame.

mod common;

use common::{drive_config, node};
use nerve_can::{CanId, Frame};
use nerve_cia402::codec::{
    Emcy, Expedited, Heartbeat, Message, Nmt, NmtCommand, NmtState, Rpdo1, SdoRequest, SdoResponse,
    Sync,
};
use nerve_cia402::state::controlword;
use nerve_cia402::{
    AbortCode, Actuation, Address, DriveState, EmcyFault, NodeState, SimDrive, emcy_code,
};

const MS: u64 = 1_000_000;

fn at(index: u16, sub: u8) -> Address {
    Address { index, sub }
}

struct Bench {
    drive: SimDrive,
    now_ns: u64,
}

impl Bench {
    fn new(config: nerve_cia402::DriveConfig) -> Self {
        let mut drive = SimDrive::new(config).unwrap();
        let mut out = Vec::new();
        drive.power_on(0, &mut out);
        assert_eq!(
            out.iter()
                .map(|f| Message::decode(f).unwrap())
                .collect::<Vec<_>>(),
            [Message::Heartbeat(Heartbeat {
                node: node(1),
                state: NmtState::BootUp
            })]
        );
        Self { drive, now_ns: 0 }
    }

    fn frame(&mut self, frame: Frame) -> Vec<Message> {
        let mut out = Vec::new();
        self.drive.on_frame(self.now_ns, &frame, &mut out);
        out.iter().map(|f| Message::decode(f).unwrap()).collect()
    }

    fn poll(&mut self, now_ns: u64) -> Vec<Message> {
        self.now_ns = now_ns;
        let mut out = Vec::new();
        self.drive.poll(now_ns, &mut out);
        out.iter().map(|f| Message::decode(f).unwrap()).collect()
    }

    fn sdo(&mut self, request: SdoRequest) -> Option<SdoResponse> {
        let answers = self.frame(request.encode(node(1)));
        match answers.as_slice() {
            [] => None,
            [Message::SdoResponse { node: n, response }] if *n == node(1) => Some(*response),
            other => panic!("unexpected answer {other:?}"),
        }
    }

    fn read(&mut self, at: Address) -> Result<u32, AbortCode> {
        match self.sdo(SdoRequest::Upload { at }).expect("an answer") {
            SdoResponse::Upload { at: a, data } if a == at => Ok(data.value()),
            SdoResponse::Abort { at: a, code } if a == at => Err(code),
            other => panic!("{other:?}"),
        }
    }

    fn write(&mut self, at: Address, value: u32, size: u8) -> Result<(), AbortCode> {
        let request = SdoRequest::Download {
            at,
            data: Expedited::new(value, size),
            size_indicated: true,
        };
        match self.sdo(request).expect("an answer") {
            SdoResponse::Download { at: a } if a == at => Ok(()),
            SdoResponse::Abort { at: a, code } if a == at => Err(code),
            other => panic!("{other:?}"),
        }
    }

    fn nmt(&mut self, command: NmtCommand) -> Vec<Message> {
        self.frame(
            Nmt {
                command,
                node: Some(node(1)),
            }
            .encode(),
        )
    }

    fn sync(&mut self) -> Vec<Message> {
        self.frame(Sync { counter: None }.encode())
    }

    fn rpdo(&mut self, controlword: u16, target_torque: i16) {
        let out = self.frame(
            Rpdo1 {
                controlword,
                target_torque,
            }
            .encode(node(1)),
        );
        assert!(out.is_empty());
    }

    /// RPDO1 = controlword + torque and TPDO1 = statusword, as the master maps them.
    fn map_pdos(&mut self) {
        let writes: [(Address, u32, u8); 10] = [
            (at(0x1600, 0), 0, 1),
            (at(0x1600, 1), 0x6040_0010, 4),
            (at(0x1600, 2), 0x6071_0010, 4),
            (at(0x1600, 0), 2, 1),
            (at(0x1400, 1), 0x201, 4),
            (at(0x1A00, 0), 0, 1),
            (at(0x1A00, 1), 0x6041_0010, 4),
            (at(0x1A00, 0), 1, 1),
            (at(0x1800, 1), 0x4000_0181, 4),
            (at(0x6060, 0), 10, 1),
        ];
        for (a, v, s) in writes {
            self.write(a, v, s).unwrap_or_else(|e| panic!("{a}: {e}"));
        }
    }

    fn enable(&mut self) {
        self.map_pdos();
        self.nmt(NmtCommand::Start);
        for cw in [
            controlword::SHUTDOWN,
            controlword::SWITCH_ON,
            controlword::ENABLE_OPERATION,
        ] {
            self.rpdo(cw, 0);
            self.sync();
        }
        assert_eq!(self.drive.status().state, DriveState::OperationEnabled);
    }
}

fn bench() -> Bench {
    Bench::new(drive_config(1))
}

#[test]
fn reads_return_the_objects_with_their_sizes() {
    let mut b = bench();
    assert_eq!(b.read(at(0x1000, 0)), Ok(0x0002_0192));
    assert_eq!(b.read(at(0x6076, 0)), Ok(2500));
    assert_eq!(b.read(at(0x6041, 0)), Ok(0x0240));
    assert_eq!(b.read(at(0x1016, 0)), Ok(1));
    assert_eq!(
        b.read(at(0x1400, 1)),
        Ok(0x8000_0201),
        "RPDO1 disabled at boot"
    );
    let Some(SdoResponse::Upload { data, .. }) = b.sdo(SdoRequest::Upload { at: at(0x6041, 0) })
    else {
        panic!()
    };
    assert_eq!(data.size(), 2);
}

#[test]
fn unknown_objects_sub_indices_read_only_objects_and_bad_values_are_aborted() {
    let mut b = bench();
    assert_eq!(b.read(at(0x2000, 0)), Err(AbortCode::NO_OBJECT));
    assert_eq!(b.read(at(0x1000, 1)), Err(AbortCode::NO_SUB_INDEX));
    assert_eq!(b.read(at(0x1400, 3)), Err(AbortCode::NO_SUB_INDEX));
    assert_eq!(b.write(at(0x6041, 0), 0, 2), Err(AbortCode::READ_ONLY));
    assert_eq!(b.write(at(0x1000, 0), 0, 4), Err(AbortCode::READ_ONLY));
    assert_eq!(b.write(at(0x6060, 0), 3, 1), Err(AbortCode::VALUE_RANGE));
    assert_eq!(
        b.write(at(0x6060, 0), 10, 2),
        Err(AbortCode::LENGTH_MISMATCH)
    );
    assert_eq!(b.write(at(0x6007, 0), 9, 2), Err(AbortCode::VALUE_RANGE));
    assert_eq!(b.write(at(0x1400, 2), 255, 1), Err(AbortCode::VALUE_RANGE));
    assert_eq!(
        b.write(at(0x1400, 1), 0x2000_0201, 4),
        Err(AbortCode::VALUE_RANGE)
    );
    assert_eq!(b.write(at(0x6060, 0), 10, 1), Ok(()));
    assert_eq!(b.read(at(0x6061, 0)), Ok(10));
    // An SDO command the server does not speak (segmented upload response is for clients).
    let frame = Frame::data(
        CanId::standard(0x601).unwrap(),
        &[0x21, 0x00, 0x10, 0x00, 0, 0, 0, 0],
    )
    .unwrap();
    assert_eq!(
        b.frame(frame),
        [Message::SdoResponse {
            node: node(1),
            response: SdoResponse::Abort {
                at: at(0x1000, 0),
                code: AbortCode::UNKNOWN_COMMAND
            }
        }]
    );
}

#[test]
fn a_drive_that_rejects_mode_10_aborts_with_value_range() {
    let mut config = drive_config(1);
    config.faults.reject_mode_cst = true;
    let mut b = Bench::new(config);
    assert_eq!(b.write(at(0x6060, 0), 10, 1), Err(AbortCode::VALUE_RANGE));
    assert_eq!(b.read(at(0x6061, 0)), Ok(0));
}

#[test]
fn pdo_mapping_follows_the_cia_301_procedure() {
    let mut b = bench();
    // Objects of the wrong direction or length cannot be mapped.
    assert_eq!(
        b.write(at(0x1600, 1), 0x6041_0010, 4),
        Err(AbortCode::NOT_MAPPABLE)
    );
    assert_eq!(
        b.write(at(0x1600, 1), 0x6040_0020, 4),
        Err(AbortCode::NOT_MAPPABLE)
    );
    assert_eq!(
        b.write(at(0x1A00, 1), 0x2000_0010, 4),
        Err(AbortCode::NOT_MAPPABLE)
    );
    // More than 64 bits do not fit a PDO.
    for (sub, entry) in [(1, 0x6064_0020), (2, 0x606C_0020), (3, 0x6041_0010)] {
        b.write(at(0x1A00, sub), entry, 4).unwrap();
    }
    assert_eq!(b.write(at(0x1A00, 0), 3, 1), Err(AbortCode::PDO_TOO_LONG));
    assert_eq!(b.write(at(0x1A00, 0), 2, 1), Ok(()));
    // Entries change only while the count is 0, the mapping only while the PDO is invalid.
    assert_eq!(
        b.write(at(0x1A00, 1), 0x6041_0010, 4),
        Err(AbortCode::DEVICE_STATE)
    );
    b.write(at(0x1800, 1), 0x181, 4).unwrap();
    assert_eq!(b.write(at(0x1A00, 0), 0, 1), Err(AbortCode::DEVICE_STATE));
    // A valid PDO keeps its COB-ID.
    assert_eq!(
        b.write(at(0x1800, 1), 0x182, 4),
        Err(AbortCode::VALUE_RANGE)
    );
    // Mapped as written: position then velocity, on every SYNC once operational.
    assert!(b.sync().is_empty(), "no PDOs in pre-operational");
    b.nmt(NmtCommand::Start);
    b.drive.set_measured(nerve_cia402::JointMeasurement {
        position_rad: 1.0,
        velocity_rad_s: -2.0,
        torque_nm: 0.0,
    });
    let out = b.sync();
    let [
        Message::Tpdo {
            number: 1, data, ..
        },
    ] = out.as_slice()
    else {
        panic!("{out:?}")
    };
    let d = data.as_slice();
    let scaling = *b.drive.scaling();
    assert_eq!(d.len(), 8);
    assert_eq!(
        i32::from_le_bytes([d[0], d[1], d[2], d[3]]),
        scaling.angle_to_increments(1.0)
    );
    assert_eq!(
        i32::from_le_bytes([d[4], d[5], d[6], d[7]]),
        scaling.velocity_to_increments_per_s(-2.0)
    );
}

#[test]
fn a_target_torque_takes_effect_at_the_next_sync() {
    let mut b = bench();
    b.enable();
    b.rpdo(controlword::ENABLE_OPERATION, 400);
    assert_eq!(b.drive.actuation(), Actuation::Torque(0.0));
    b.sync();
    assert_eq!(b.drive.actuation(), Actuation::Torque(100.0));
    // A short RPDO is not processed and reported.
    let short = Frame::data(CanId::standard(0x201).unwrap(), &[0x0F]).unwrap();
    assert!(b.frame(short).is_empty());
    let out = b.sync();
    assert!(
        out.iter().any(|m| matches!(
            m,
            Message::Emcy(Emcy {
                code: emcy_code::PDO_LENGTH,
                ..
            })
        )),
        "{out:?}"
    );
    assert_eq!(b.drive.actuation(), Actuation::Torque(100.0));
}

#[test]
fn quick_stop_brakes_and_enable_operation_resumes() {
    let mut b = bench();
    b.enable();
    b.rpdo(controlword::QUICK_STOP, 0);
    b.sync();
    assert_eq!(b.drive.status().state, DriveState::QuickStopActive);
    assert_eq!(b.drive.actuation(), Actuation::Brake);
    assert_eq!(b.drive.statusword() & 0x6F, 0x07);
    b.rpdo(controlword::ENABLE_OPERATION, 0);
    b.sync();
    assert_eq!(b.drive.status().state, DriveState::OperationEnabled);
}

#[test]
fn stopped_nodes_answer_no_sdo_and_leaving_operational_executes_0x6007() {
    let mut b = bench();
    b.enable();
    b.write(at(0x6007, 0), 3, 2).unwrap();
    b.nmt(NmtCommand::Stop);
    assert_eq!(b.drive.status().nmt, NodeState::Stopped);
    assert_eq!(b.drive.status().state, DriveState::QuickStopActive);
    assert_eq!(b.sdo(SdoRequest::Upload { at: at(0x1000, 0) }), None);
    assert!(b.sync().is_empty());
}

#[test]
fn heartbeats_are_produced_at_the_0x1017_period() {
    let mut b = bench();
    assert!(b.poll(MS * 1000).is_empty(), "0x1017 = 0: no heartbeat");
    b.write(at(0x1017, 0), 10, 2).unwrap();
    assert!(b.poll(MS * 1005).is_empty());
    assert_eq!(
        b.poll(MS * 1010),
        [Message::Heartbeat(Heartbeat {
            node: node(1),
            state: NmtState::PreOperational
        })]
    );
    assert!(b.poll(MS * 1015).is_empty());
    assert_eq!(b.poll(MS * 1020).len(), 1);
}

#[test]
fn a_lost_master_with_option_1_is_a_fault_with_emcy_8130_and_fault_reset_clears_it() {
    let mut b = bench();
    b.enable();
    b.write(at(0x1016, 1), 127 << 16 | 50, 4).unwrap();
    assert_eq!(b.read(at(0x6007, 0)), Ok(1), "CiA 402 default: fault");
    // Monitoring starts with the first heartbeat.
    assert!(b.poll(MS * 500).is_empty());
    b.now_ns = MS * 500;
    b.frame(
        Heartbeat {
            node: nerve_cia402::NodeId::new(127).unwrap(),
            state: NmtState::Operational,
        }
        .encode(),
    );
    assert!(b.poll(MS * 550).is_empty());
    let out = b.poll(MS * 551);
    let emcys: Vec<u16> = out
        .iter()
        .filter_map(|m| match m {
            Message::Emcy(e) => Some(e.code),
            _ => None,
        })
        .collect();
    assert_eq!(
        emcys,
        [0x8130],
        "one EMCY: the heartbeat error that faulted the drive"
    );
    let status = b.drive.status();
    assert_eq!(status.heartbeat_consumer_fired_at_ns, Some(MS * 551));
    assert!(status.state.is_fault());
    assert_eq!(b.read(at(0x1001, 0)), Ok(0x11), "generic + communication");
    b.sync();
    assert_eq!(b.drive.status().state, DriveState::Fault);
    assert_eq!(b.drive.actuation(), Actuation::Brake);
    // Fault reset: the rising edge of bit 7.
    b.rpdo(controlword::FAULT_RESET, 0);
    let out = b.sync();
    assert!(
        out.iter()
            .any(|m| matches!(m, Message::Emcy(Emcy { code: 0, .. })))
    );
    assert_eq!(b.drive.status().state, DriveState::SwitchOnDisabled);
    assert_eq!(b.read(at(0x1001, 0)), Ok(0));
}

#[test]
fn an_emcy_hook_faults_the_drive_at_its_time() {
    let mut config = drive_config(1);
    config.faults.emcy = Some(EmcyFault {
        at_ns: MS * 10,
        code: 0x2310,
    });
    let mut b = Bench::new(config);
    assert!(b.poll(MS * 9).is_empty());
    let out = b.poll(MS * 10);
    assert!(matches!(
        out.as_slice(),
        [Message::Emcy(Emcy {
            code: 0x2310,
            register: 0x03,
            ..
        })]
    ));
    assert_eq!(b.drive.status().emergency, Some(0x2310));
    assert!(b.poll(MS * 20).is_empty(), "raised once");
}

#[test]
fn reset_communication_forgets_the_pdo_setup_and_boots_again() {
    let mut b = bench();
    b.map_pdos();
    assert_eq!(b.read(at(0x1400, 1)), Ok(0x201));
    let out = b.nmt(NmtCommand::ResetCommunication);
    assert_eq!(
        out,
        [Message::Heartbeat(Heartbeat {
            node: node(1),
            state: NmtState::BootUp
        })]
    );
    assert_eq!(b.read(at(0x1400, 1)), Ok(0x8000_0201));
    // The application objects stay.
    assert_eq!(b.read(at(0x6061, 0)), Ok(10));
}
