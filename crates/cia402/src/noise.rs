//! Frames a CANopen bus carries that a master must count and leave alone, for the drive
//! simulator to put on a cell's bus: TPDOs of the wrong length and of PDOs the cell does not
//! use, SDO responses nobody asked for, heartbeats with a bad state byte, EMCYs of the wrong
//! length and of an unknown node, frames at ids of nobody, another master's SDO request,
//! extended-id and remote frames.
//!
//! None of them can change what a drive does or hides a drive's real answer: no SYNC, no
//! NMT, no RPDO, no valid heartbeat or EMCY of a drive, no frame at the drives' own TPDO ids
//! with a valid length, no error frame. Each frame is one kind of the master's
//! [`UnusedFrames`](crate::master::UnusedFrames), so a test compares the two counts.
//! Deterministic (the kinds in turn, the drives in turn); allocation-free.

use nerve_can::{CanId, Frame};

use crate::codec::NodeId;

/// The kinds, in the order [`Noise::next_frame`] sends them: the name of the master's count each
/// lands in, and whether it is a frame of a drive.
const KINDS: [(&str, bool); 10] = [
    ("tpdo_length", true),
    ("tpdo_unused", true),
    ("sdo_unsolicited", true),
    ("malformed", true),
    ("malformed", true),
    ("unknown_node", false),
    ("unknown_node", false),
    ("foreign", false),
    ("not_canopen", false),
    ("not_canopen", false),
];

/// A node id no cell of nerve's uses for a drive (the tests' drives are 1 to 8).
const STRANGER: u16 = 0x55;

/// The generator; see the module documentation.
#[derive(Debug, Clone)]
pub struct Noise {
    nodes: [u8; 128],
    drives: usize,
    next: usize,
}

/// One frame of noise: the frame, the master's count it lands in, and the drive (by the
/// cell's order) whose frame it is, if any.
#[derive(Debug, Clone, Copy)]
pub struct NoiseFrame {
    pub frame: Frame,
    pub kind: &'static str,
    /// `kind`'s place in [`Noise::kinds`].
    pub kind_index: usize,
    pub drive: Option<usize>,
}

impl Noise {
    /// Noise for the drives with these node ids (at least one).
    pub fn new(drives: &[NodeId]) -> Self {
        assert!(!drives.is_empty(), "noise needs a drive");
        let mut nodes = [0; 128];
        for (i, n) in drives.iter().enumerate().take(128) {
            nodes[i] = n.get();
        }
        Self {
            nodes,
            drives: drives.len().min(128),
            next: 0,
        }
    }

    /// Every kind's name, each once, in [`KINDS`]' order.
    pub fn kinds() -> impl Iterator<Item = &'static str> {
        KINDS
            .iter()
            .enumerate()
            .filter(|(i, (k, _))| KINDS[..*i].iter().all(|(o, _)| o != k))
            .map(|(_, (k, _))| *k)
    }

    /// The next frame.
    pub fn next_frame(&mut self) -> NoiseFrame {
        let i = self.next;
        self.next = self.next.wrapping_add(1);
        let slot = i % KINDS.len();
        let drive = (i / KINDS.len()) % self.drives;
        let node = u16::from(self.nodes[drive]);
        let data = |id: u16, bytes: &[u8]| {
            Frame::data(CanId::standard(id).expect("11-bit"), bytes).expect("at most 8 bytes")
        };
        let frame = match slot {
            // TPDO1 with 3 bytes where the mapping has 8.
            0 => data(0x180 + node, &[0x27, 0x16, 0x00]),
            // TPDO3, which the cell does not use.
            1 => data(0x380 + node, &[0; 8]),
            // A download confirmation of 0x2000:00 while no SDO is outstanding.
            2 => data(0x580 + node, &[0x60, 0x00, 0x20, 0x00, 0, 0, 0, 0]),
            // A heartbeat whose state byte is no NMT state.
            3 => data(0x700 + node, &[0x42]),
            // An EMCY of 3 bytes (CiA 301's has 8).
            4 => data(0x080 + node, &[0x10, 0x81, 0x11]),
            // A valid EMCY of a node that is none of the cell's.
            5 => data(0x080 + STRANGER, &[0x00, 0x10, 0x01, 0, 0, 0, 0, 0]),
            // An id of nobody (TIME, which the cell does not use).
            6 => data(0x100, &[0, 0, 0, 0, 0, 0]),
            // Another master's SDO request to a stranger.
            7 => data(0x600 + STRANGER, &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]),
            // An extended-id frame.
            8 => Frame::data(CanId::extended(0x1ABC_DE00).expect("29-bit"), &[1, 2, 3])
                .expect("3 bytes"),
            // A remote frame at an LSS id.
            _ => Frame::remote(CanId::standard(0x7E5).expect("11-bit"), 8).expect("dlc 8"),
        };
        let (kind, of_drive) = KINDS[slot];
        NoiseFrame {
            frame,
            kind,
            kind_index: Self::kinds().position(|k| k == kind).unwrap_or(0),
            drive: of_drive.then_some(drive),
        }
    }
}
