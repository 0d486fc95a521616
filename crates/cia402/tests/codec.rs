//! Golden bytes for every frame the master and the drives send, and decoders that take any
//! bytes without panicking.

use nerve_can::{CanId, Frame};
use nerve_cia402::codec::{
    Emcy, Expedited, Heartbeat, Message, Nmt, NmtCommand, NmtState, PdoData, Rpdo1, SdoRequest,
    SdoResponse, Sync, Tpdo1, Tpdo2, is_sync,
};
use nerve_cia402::{AbortCode, Address, NodeId};
use proptest::prelude::*;

fn node(id: u8) -> NodeId {
    NodeId::new(id).unwrap()
}

fn at(index: u16, sub: u8) -> Address {
    Address { index, sub }
}

/// The frame's COB-ID and data bytes.
fn wire(frame: &Frame) -> (u32, Vec<u8>) {
    let d = frame.as_data().expect("a data frame");
    assert!(!d.id().is_extended());
    (d.id().raw(), d.data().to_vec())
}

fn check(frame: Frame, cob_id: u32, bytes: &[u8], message: Message) {
    assert_eq!(wire(&frame), (cob_id, bytes.to_vec()), "{message:?}");
    assert_eq!(Message::decode(&frame), Ok(message));
}

#[test]
fn nmt_commands() {
    let start = Nmt {
        command: NmtCommand::Start,
        node: Some(node(5)),
    };
    check(start.encode(), 0x000, &[0x01, 0x05], Message::Nmt(start));
    let reset_all = Nmt {
        command: NmtCommand::ResetCommunication,
        node: None,
    };
    check(
        reset_all.encode(),
        0x000,
        &[0x82, 0x00],
        Message::Nmt(reset_all),
    );
    for (command, cs) in [
        (NmtCommand::Stop, 0x02),
        (NmtCommand::EnterPreOperational, 0x80),
        (NmtCommand::ResetNode, 0x81),
    ] {
        let nmt = Nmt {
            command,
            node: Some(node(127)),
        };
        check(nmt.encode(), 0x000, &[cs, 0x7F], Message::Nmt(nmt));
    }
}

#[test]
fn sync_with_and_without_counter() {
    let plain = Sync { counter: None };
    check(plain.encode(), 0x080, &[], Message::Sync(plain));
    let counted = Sync { counter: Some(3) };
    check(counted.encode(), 0x080, &[0x03], Message::Sync(counted));
    assert!(is_sync(&plain.encode()) && is_sync(&counted.encode()));
    let emcy_of_node_1 = Frame::data(CanId::standard(0x081).unwrap(), &[0; 8]).unwrap();
    assert!(!is_sync(&emcy_of_node_1));
}

#[test]
fn sdo_downloads_of_each_size() {
    let cases = [
        (
            at(0x6060, 0),
            10,
            1,
            [0x2F, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0],
        ),
        (
            at(0x1017, 0),
            100,
            2,
            [0x2B, 0x17, 0x10, 0x00, 0x64, 0, 0, 0],
        ),
        (
            at(0x2000, 7),
            0x0A0B0C,
            3,
            [0x27, 0x00, 0x20, 0x07, 0x0C, 0x0B, 0x0A, 0],
        ),
        (
            at(0x1016, 1),
            0x007F_0064,
            4,
            [0x23, 0x16, 0x10, 0x01, 0x64, 0x00, 0x7F, 0x00],
        ),
    ];
    for (at, value, size, bytes) in cases {
        let request = SdoRequest::Download {
            at,
            data: Expedited::new(value, size),
            size_indicated: true,
        };
        check(
            request.encode(node(2)),
            0x602,
            &bytes,
            Message::SdoRequest {
                node: node(2),
                request,
            },
        );
    }
    // Size not indicated: four bytes, the server takes the object's size.
    let frame = Frame::data(
        CanId::standard(0x602).unwrap(),
        &[0x22, 0x40, 0x60, 0x00, 0x0F, 0x00, 0x00, 0x00],
    )
    .unwrap();
    let Ok(Message::SdoRequest {
        request:
            SdoRequest::Download {
                data,
                size_indicated: false,
                ..
            },
        ..
    }) = Message::decode(&frame)
    else {
        panic!()
    };
    assert_eq!((data.size(), data.value()), (4, 0x0F));
}

#[test]
fn sdo_uploads_responses_and_aborts() {
    let upload = SdoRequest::Upload { at: at(0x1000, 0) };
    check(
        upload.encode(node(2)),
        0x602,
        &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0],
        Message::SdoRequest {
            node: node(2),
            request: upload,
        },
    );
    let answers = [
        (
            SdoResponse::Upload {
                at: at(0x1000, 0),
                data: Expedited::new(0x0002_0192, 4),
            },
            [0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00],
        ),
        (
            SdoResponse::Upload {
                at: at(0x6041, 0),
                data: Expedited::new(0x0237, 2),
            },
            [0x4B, 0x41, 0x60, 0x00, 0x37, 0x02, 0x00, 0x00],
        ),
        (
            SdoResponse::Upload {
                at: at(0x6061, 0),
                data: Expedited::new(10, 1),
            },
            [0x4F, 0x61, 0x60, 0x00, 0x0A, 0x00, 0x00, 0x00],
        ),
        (
            SdoResponse::Download { at: at(0x6060, 0) },
            [0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0],
        ),
        (
            SdoResponse::Abort {
                at: at(0x6060, 0),
                code: AbortCode::VALUE_RANGE,
            },
            [0x80, 0x60, 0x60, 0x00, 0x30, 0x00, 0x09, 0x06],
        ),
        // A segmented upload of 0x1008 (CiA 301 7.2.4.3.4-7): 11 bytes announced, then
        // 7 bytes (toggle clear, n = 0) and the last 4 (toggle set, n = 3, c).
        (
            SdoResponse::UploadInitiated {
                at: at(0x1008, 0),
                size: Some(11),
            },
            [0x41, 0x08, 0x10, 0x00, 11, 0, 0, 0],
        ),
        (
            SdoResponse::UploadSegment {
                toggle: false,
                data: *b"AX-40 S",
                len: 7,
                last: false,
            },
            [0x00, b'A', b'X', b'-', b'4', b'0', b' ', b'S'],
        ),
        (
            SdoResponse::UploadSegment {
                toggle: true,
                data: [b'e', b'r', b'v', b'o', 0, 0, 0],
                len: 4,
                last: true,
            },
            [0x17, b'e', b'r', b'v', b'o', 0, 0, 0],
        ),
    ];
    for (response, bytes) in answers {
        check(
            response.encode(node(2)),
            0x582,
            &bytes,
            Message::SdoResponse {
                node: node(2),
                response,
            },
        );
    }
    for (toggle, command) in [(false, 0x60), (true, 0x70)] {
        let request = SdoRequest::UploadSegment { toggle };
        check(
            request.encode(node(2)),
            0x602,
            &[command, 0, 0, 0, 0, 0, 0, 0],
            Message::SdoRequest {
                node: node(2),
                request,
            },
        );
    }
    let abort = SdoRequest::Abort {
        at: at(0x1000, 0),
        code: AbortCode::TIMEOUT,
    };
    check(
        abort.encode(node(9)),
        0x609,
        &[0x80, 0x00, 0x10, 0x00, 0x00, 0x00, 0x04, 0x05],
        Message::SdoRequest {
            node: node(9),
            request: abort,
        },
    );
    assert_eq!(
        AbortCode::NO_OBJECT.to_string(),
        "0x06020000 (object does not exist in the object dictionary)"
    );
}

#[test]
fn pdos_are_little_endian_in_mapping_order() {
    let rpdo = Rpdo1 {
        controlword: 0x000F,
        target_torque: -400,
    };
    let frame = rpdo.encode(node(1));
    assert_eq!(wire(&frame), (0x201, vec![0x0F, 0x00, 0x70, 0xFE]));
    let Ok(Message::Rpdo {
        number: 1, data, ..
    }) = Message::decode(&frame)
    else {
        panic!()
    };
    assert_eq!(Rpdo1::from_data(data.as_slice()), Ok(rpdo));

    let tpdo1 = Tpdo1 {
        statusword: 0x1237,
        position: -2,
        torque: 400,
    };
    let frame = tpdo1.encode(node(1));
    assert_eq!(
        wire(&frame),
        (0x181, vec![0x37, 0x12, 0xFE, 0xFF, 0xFF, 0xFF, 0x90, 0x01])
    );
    assert_eq!(
        Message::decode(&frame),
        Ok(Message::Tpdo {
            number: 1,
            node: node(1),
            data: PdoData::new(&[0x37, 0x12, 0xFE, 0xFF, 0xFF, 0xFF, 0x90, 0x01])
        })
    );
    assert_eq!(Tpdo1::from_data(&wire(&frame).1), Ok(tpdo1));

    let tpdo2 = Tpdo2 {
        velocity: 0x0102_0304,
    };
    let frame = tpdo2.encode(node(1));
    assert_eq!(wire(&frame), (0x281, vec![0x04, 0x03, 0x02, 0x01]));
    assert_eq!(Tpdo2::from_data(&wire(&frame).1), Ok(tpdo2));
    assert!(Tpdo2::from_data(&[1, 2, 3]).is_err());
}

#[test]
fn emergency_and_heartbeat() {
    let emcy = Emcy {
        node: node(3),
        code: 0x2310,
        register: 0x03,
        vendor: [1, 2, 3, 4, 5],
    };
    check(
        emcy.encode(),
        0x083,
        &[0x10, 0x23, 0x03, 1, 2, 3, 4, 5],
        Message::Emcy(emcy),
    );
    for (state, byte) in [
        (NmtState::BootUp, 0x00),
        (NmtState::Stopped, 0x04),
        (NmtState::Operational, 0x05),
        (NmtState::PreOperational, 0x7F),
    ] {
        let hb = Heartbeat {
            node: node(4),
            state,
        };
        check(hb.encode(), 0x704, &[byte], Message::Heartbeat(hb));
    }
}

#[test]
fn malformed_frames_are_errors_naming_the_problem() {
    let decode = |id: u16, data: &[u8]| {
        Message::decode(&Frame::data(CanId::standard(id).unwrap(), data).unwrap())
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        decode(0x000, &[0x01]),
        "an NMT command must have 2 data bytes, this one has 1"
    );
    assert_eq!(
        decode(0x000, &[0x07, 0]),
        "unknown NMT command specifier 0x07"
    );
    assert_eq!(
        decode(0x000, &[0x01, 200]),
        "node id 200 is out of range (1..=127)"
    );
    assert_eq!(
        decode(0x080, &[0]),
        "SYNC counter 0 is out of range (1..=240)"
    );
    assert_eq!(
        decode(0x701, &[0x03]),
        "unknown NMT state 0x03 in a heartbeat"
    );
    assert_eq!(
        decode(0x601, &[0x21, 0x00, 0x10, 0x00, 0, 0, 0, 0]),
        "SDO command 0x21 for 0x1000:00 is not an expedited transfer"
    );
    assert_eq!(
        decode(0x100, &[]),
        "COB-ID 0x100 is not a message of the predefined connection set nerve uses"
    );
    assert_eq!(
        decode(0x700, &[0]),
        "COB-ID 0x700 is not a message of the predefined connection set nerve uses"
    );
    let remote = Frame::remote(CanId::standard(0x701).unwrap(), 1).unwrap();
    assert!(Message::decode(&remote).is_err());
}

fn standard_frame() -> impl Strategy<Value = Frame> {
    (0..=0x7FFu16, prop::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, data)| Frame::data(CanId::standard(id).unwrap(), &data).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(5000))]

    #[test]
    fn any_frame_decodes_to_a_message_or_an_error(frame in standard_frame()) {
        let _ = Message::decode(&frame);
    }

    /// Every COB-ID the master and drives use, with any payload: the typed decoders too.
    #[test]
    fn any_payload_of_each_kind_decodes_or_errors(
        function in prop::sample::select(vec![0x000u16, 0x080, 0x180, 0x200, 0x280, 0x580, 0x600, 0x700]),
        id in 0..=0x7Fu16,
        data in prop::collection::vec(any::<u8>(), 0..=8),
    ) {
        let frame = Frame::data(CanId::standard(function | id).unwrap(), &data).unwrap();
        let _ = Message::decode(&frame);
        let _ = Rpdo1::from_data(&data);
        let _ = Tpdo1::from_data(&data);
        let _ = Tpdo2::from_data(&data);
    }

    #[test]
    fn pdos_round_trip(statusword: u16, position: i32, torque: i16, velocity: i32, id in 1..=127u8) {
        let t1 = Tpdo1 { statusword, position, torque };
        prop_assert_eq!(Tpdo1::from_data(&wire(&t1.encode(node(id))).1), Ok(t1));
        let t2 = Tpdo2 { velocity };
        prop_assert_eq!(Tpdo2::from_data(&wire(&t2.encode(node(id))).1), Ok(t2));
        let r = Rpdo1 { controlword: statusword, target_torque: torque };
        prop_assert_eq!(Rpdo1::from_data(&wire(&r.encode(node(id))).1), Ok(r));
    }

    #[test]
    fn sdo_transfers_round_trip(index: u16, sub: u8, value: u32, size in 1..=4u8, id in 1..=127u8) {
        let data = Expedited::new(value, size);
        let request = SdoRequest::Download { at: at(index, sub), data, size_indicated: true };
        prop_assert_eq!(
            Message::decode(&request.encode(node(id))),
            Ok(Message::SdoRequest { node: node(id), request })
        );
        let response = SdoResponse::Upload { at: at(index, sub), data };
        prop_assert_eq!(
            Message::decode(&response.encode(node(id))),
            Ok(Message::SdoResponse { node: node(id), response })
        );
    }
}
