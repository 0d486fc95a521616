//! python-can's udp_multicast datagram: golden bytes, round trips and hostile input.

use nerve_can::datagram::{DatagramError, MAX_DATAGRAM_LEN, decode, encode};
use nerve_can::{CanId, ErrorFrame, Frame, FrameError, error_class};
use proptest::prelude::*;

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn encoded(frame: &Frame, timestamp_s: f64) -> Vec<u8> {
    let mut out = [0; MAX_DATAGRAM_LEN];
    let len = encode(frame, timestamp_s, &mut out);
    out[..len].to_vec()
}

/// `can.interfaces.udp_multicast.utils.pack_message` of python-can 4.6.1 (msgpack 1.1),
/// printed as hex, for each frame below.
const PYTHON_CAN_DATAGRAMS: [(&str, f64); 4] = [
    // Message(timestamp=1.5, arbitration_id=0x181, data=[0x2A, 0x36], is_extended_id=False)
    (
        "8ba974696d657374616d70cb3ff8000000000000ae6172626974726174696f6e5f6964cd0181ae69735f65\
         7874656e6465645f6964c2af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65\
         c2a76368616e6e656cc0a3646c6302a464617461c4022a36a569735f6664c2ae626974726174655f737769\
         746368c2b56572726f725f73746174655f696e64696361746f72c2",
        1.5,
    ),
    // Message(arbitration_id=0x1234567, data=bytes(range(8)), is_extended_id=True)
    (
        "8ba974696d657374616d70cb0000000000000000ae6172626974726174696f6e5f6964ce01234567ae6973\
         5f657874656e6465645f6964c3af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f667261\
         6d65c2a76368616e6e656cc0a3646c6308a464617461c4080001020304050607a569735f6664c2ae626974\
         726174655f737769746368c2b56572726f725f73746174655f696e64696361746f72c2",
        0.0,
    ),
    // Message(timestamp=2.25, arbitration_id=0x701, is_remote_frame=True, dlc=1,
    //         is_extended_id=False)
    (
        "8ba974696d657374616d70cb4002000000000000ae6172626974726174696f6e5f6964cd0701ae69735f65\
         7874656e6465645f6964c2af69735f72656d6f74655f6672616d65c3ae69735f6572726f725f6672616d65\
         c2a76368616e6e656cc0a3646c6301a464617461c400a569735f6664c2ae626974726174655f7377697463\
         68c2b56572726f725f73746174655f696e64696361746f72c2",
        2.25,
    ),
    // Message(arbitration_id=0x40, is_error_frame=True, dlc=8,
    //         data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0]), is_extended_id=False)
    (
        "8ba974696d657374616d70cb0000000000000000ae6172626974726174696f6e5f696440ae69735f657874\
         656e6465645f6964c2af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c3a7\
         6368616e6e656cc0a3646c6308a464617461c4080020000000000000a569735f6664c2ae62697472617465\
         5f737769746368c2b56572726f725f73746174655f696e64696361746f72c2",
        0.0,
    ),
];

fn golden_frames() -> [Frame; 4] {
    let mut detail = [0; 8];
    detail[1] = 0x20;
    [
        Frame::data(CanId::standard(0x181).unwrap(), &[0x2A, 0x36]).unwrap(),
        Frame::data(
            CanId::extended(0x123_4567).unwrap(),
            &[0, 1, 2, 3, 4, 5, 6, 7],
        )
        .unwrap(),
        Frame::remote(CanId::standard(0x701).unwrap(), 1).unwrap(),
        Frame::Error(ErrorFrame::new(error_class::BUS_OFF, detail).unwrap()),
    ]
}

#[test]
fn encoding_matches_python_can_byte_for_byte() {
    for (frame, (bytes, timestamp)) in golden_frames().iter().zip(PYTHON_CAN_DATAGRAMS) {
        assert_eq!(encoded(frame, timestamp), hex(bytes), "{frame:?}");
    }
}

#[test]
fn python_can_datagrams_decode_to_the_frames() {
    for (frame, (bytes, _)) in golden_frames().iter().zip(PYTHON_CAN_DATAGRAMS) {
        assert_eq!(decode(&hex(bytes)), Ok(*frame));
    }
}

#[test]
fn the_longest_frame_fills_the_buffer_exactly() {
    let frame = Frame::data(CanId::extended(0x1FFF_FFFF).unwrap(), &[0xFF; 8]).unwrap();
    assert_eq!(encoded(&frame, 1e9).len(), MAX_DATAGRAM_LEN);
}

/// A hand-built map in the order and encodings given, for the decoder's other paths.
fn map(entries: &[(&str, &[u8])]) -> Vec<u8> {
    let mut out = vec![0x80 | entries.len() as u8];
    for (key, value) in entries {
        out.push(0xA0 | key.len() as u8);
        out.extend_from_slice(key.as_bytes());
        out.extend_from_slice(value);
    }
    out
}

#[test]
fn missing_keys_take_python_can_message_defaults() {
    // Message(arbitration_id=5, data=b"\x01"): extended by default, dlc from the data.
    let frame = decode(&map(&[("arbitration_id", &[5]), ("data", &[0xC4, 1, 1])])).unwrap();
    assert_eq!(
        frame,
        Frame::data(CanId::extended(5).unwrap(), &[1]).unwrap()
    );
    assert_eq!(
        decode(&[0x80]),
        Ok(Frame::data(CanId::extended(0).unwrap(), &[]).unwrap())
    );
}

#[test]
fn any_integer_and_float_encoding_is_accepted_and_unknown_keys_ignored() {
    let frame = decode(&map(&[
        ("timestamp", &[0xCA, 0x3F, 0xC0, 0, 0]),
        ("arbitration_id", &[0xCF, 0, 0, 0, 0, 0, 0, 0x01, 0x81]),
        ("is_extended_id", &[0xC2]),
        ("dlc", &[0xD0, 0x02]),
        ("data", &[0xC5, 0, 2, 0xAA, 0xBB]),
        ("channel", &[0xD9, 4, b'c', b'a', b'n', b'0']),
        ("is_rx", &[0xC3]),
    ]))
    .unwrap();
    assert_eq!(
        frame,
        Frame::data(CanId::standard(0x181).unwrap(), &[0xAA, 0xBB]).unwrap()
    );
}

#[test]
fn invalid_frames_are_refused_with_the_reason() {
    let cases: [(Vec<u8>, DatagramError); 10] = [
        (vec![], DatagramError::NotAMap),
        (vec![0x91, 0x00], DatagramError::NotAMap),
        (
            map(&[("arbitration_id", &[0xCD, 0x08])]),
            DatagramError::Truncated,
        ),
        (
            map(&[
                ("arbitration_id", &[0xCD, 0x08, 0x00]),
                ("is_extended_id", &[0xC2]),
            ]),
            DatagramError::Frame(FrameError::StandardIdOutOfRange(0x800)),
        ),
        (
            map(&[("arbitration_id", &[0xFF])]),
            DatagramError::OutOfRange {
                key: "arbitration_id",
            },
        ),
        (
            map(&[("dlc", &[3]), ("data", &[0xC4, 1, 0])]),
            DatagramError::DlcMismatch { dlc: 3, len: 1 },
        ),
        (
            map(&[("data", &[0xC4, 9, 0, 0, 0, 0, 0, 0, 0, 0, 0])]),
            DatagramError::Frame(FrameError::DataTooLong(9)),
        ),
        (
            map(&[("is_remote_frame", &[0xC3]), ("data", &[0xC4, 1, 0])]),
            DatagramError::RemoteWithData,
        ),
        (map(&[("is_fd", &[0xC3])]), DatagramError::CanFd),
        (
            map(&[("is_error_frame", &[1])]),
            DatagramError::WrongType {
                key: "is_error_frame",
                expected: "a bool",
            },
        ),
    ];
    for (bytes, error) in cases {
        assert_eq!(decode(&bytes), Err(error), "{bytes:02x?}");
    }
    let mut trailing = map(&[]);
    trailing.push(0xC0);
    assert_eq!(decode(&trailing), Err(DatagramError::TrailingBytes));
    assert_eq!(
        decode(&map(&[("x", &[0x90])])),
        Err(DatagramError::NestedValue)
    );
}

fn any_frame() -> impl Strategy<Value = Frame> {
    let data = (
        0..=0x7FFu32,
        any::<bool>(),
        prop::collection::vec(any::<u8>(), 0..=8),
    )
        .prop_map(|(id, extended, data)| {
            let raw = if extended { id * 0x3_FFFF } else { id };
            Frame::data(CanId::new(raw, extended).unwrap(), &data).unwrap()
        });
    let remote = (0..=0x7FFu32, 0..=8u8)
        .prop_map(|(id, dlc)| Frame::remote(CanId::standard(id as u16).unwrap(), dlc).unwrap());
    let error = (0..=0x3FFu32, any::<[u8; 8]>())
        .prop_map(|(class, data)| Frame::Error(ErrorFrame::new(class, data).unwrap()));
    prop_oneof![data, remote, error]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_bytes_decode_to_a_frame_or_an_error(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let _ = decode(&bytes);
    }

    /// Mutations of a real datagram reach deep into the decoder, unlike random bytes.
    #[test]
    fn corrupted_datagrams_never_panic(
        frame in any_frame(),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = encoded(&frame, 0.5);
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        let _ = decode(&bytes);
        let _ = decode(&bytes[..cut.index(bytes.len())]);
    }

    #[test]
    fn every_frame_round_trips(frame in any_frame(), timestamp in 0.0..2e9f64) {
        prop_assert_eq!(decode(&encoded(&frame, timestamp)), Ok(frame));
    }
}
