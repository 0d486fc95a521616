//! CANopen frames (CiA 301, predefined connection set) as typed values: NMT, SYNC, EMCY,
//! PDOs, expedited SDO and heartbeat. Each type encodes to a [`Frame`] and decodes from one;
//! [`Message::decode`] sorts any frame by its COB-ID. Decoders return an error for anything
//! malformed, never panic.

use std::fmt;

use nerve_can::{CanId, DataFrame, Frame};

/// A CANopen node id, 1 to 127.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    pub const fn new(id: u8) -> Result<Self, DecodeError> {
        if id >= 1 && id <= 127 {
            Ok(Self(id))
        } else {
            Err(DecodeError::NodeOutOfRange(id))
        }
    }

    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// COB-ID bases of the predefined connection set.
pub mod cob {
    pub const NMT: u16 = 0x000;
    pub const SYNC: u16 = 0x080;
    pub const EMCY: u16 = 0x080;
    pub const TPDO: [u16; 4] = [0x180, 0x280, 0x380, 0x480];
    pub const RPDO: [u16; 4] = [0x200, 0x300, 0x400, 0x500];
    /// Server to client (the drive's answer).
    pub const SDO_RESPONSE: u16 = 0x580;
    /// Client to server (the master's request).
    pub const SDO_REQUEST: u16 = 0x600;
    pub const HEARTBEAT: u16 = 0x700;
}

/// Why a frame is not the CANopen message it was read as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("not a CANopen frame (extended id, remote or error frame)")]
    NotCanOpen,
    #[error("{what} must have {expected} data bytes, this one has {got}")]
    Length {
        what: &'static str,
        expected: &'static str,
        got: usize,
    },
    #[error("{what} must have {expected} data bytes (its mapping's), this one has {got}")]
    MappedLength {
        what: &'static str,
        expected: u8,
        got: usize,
    },
    #[error("node id {0} is out of range (1..=127)")]
    NodeOutOfRange(u8),
    #[error("unknown NMT command specifier {0:#04x}")]
    UnknownNmtCommand(u8),
    #[error("unknown NMT state {0:#04x} in a heartbeat")]
    UnknownNmtState(u8),
    #[error("SYNC counter {0} is out of range (1..=240)")]
    SyncCounter(u8),
    #[error("SDO command {command:#04x} for {index:#06x}:{sub:02x} is not an expedited transfer")]
    SdoCommand { command: u8, index: u16, sub: u8 },
    #[error("COB-ID {0:#05x} is not a message of the predefined connection set nerve uses")]
    UnknownCobId(u16),
}

fn data_of(frame: &Frame) -> Result<(u16, &[u8]), DecodeError> {
    match frame {
        Frame::Data(f) if !f.id().is_extended() => Ok((f.id().raw() as u16, f.data())),
        _ => Err(DecodeError::NotCanOpen),
    }
}

/// A standard-id data frame. Every COB-ID of the predefined set is below 0x780 + 128 and
/// every CANopen payload at most 8 bytes, so building one cannot fail.
fn frame(cob_id: u16, data: &[u8]) -> Frame {
    let id = CanId::standard(cob_id).expect("CANopen COB-IDs are 11-bit");
    Frame::Data(DataFrame::new(id, data).expect("CANopen payloads are at most 8 bytes"))
}

fn node_cob(base: u16, node: NodeId) -> u16 {
    base + u16::from(node.get())
}

fn split_cob(cob_id: u16) -> (u16, u8) {
    (cob_id & 0x780, (cob_id & 0x7F) as u8)
}

fn exact<'a>(
    data: &'a [u8],
    len: usize,
    what: &'static str,
    expected: &'static str,
) -> Result<&'a [u8], DecodeError> {
    if data.len() == len {
        Ok(data)
    } else {
        Err(DecodeError::Length {
            what,
            expected,
            got: data.len(),
        })
    }
}

/// NMT command specifiers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    Start = 0x01,
    Stop = 0x02,
    EnterPreOperational = 0x80,
    ResetNode = 0x81,
    ResetCommunication = 0x82,
}

/// An NMT command to one node or (`node` = `None`) to all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nmt {
    pub command: NmtCommand,
    pub node: Option<NodeId>,
}

impl Nmt {
    pub fn encode(&self) -> Frame {
        frame(
            cob::NMT,
            &[self.command as u8, self.node.map_or(0, NodeId::get)],
        )
    }

    fn from_data(data: &[u8]) -> Result<Self, DecodeError> {
        let data = exact(data, 2, "an NMT command", "2")?;
        let command = match data[0] {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::EnterPreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            other => return Err(DecodeError::UnknownNmtCommand(other)),
        };
        let node = match data[1] {
            0 => None,
            id => Some(NodeId::new(id)?),
        };
        Ok(Self { command, node })
    }

    /// Whether this command is meant for `node`.
    pub fn addresses(&self, node: NodeId) -> bool {
        self.node.is_none_or(|n| n == node)
    }
}

/// Whether `frame` is a SYNC: a drive host moves its arm one period before handing it on.
pub fn is_sync(frame: &Frame) -> bool {
    matches!(frame, Frame::Data(f) if f.id() == CanId::standard(cob::SYNC).expect("11-bit") && f.dlc() <= 1)
}

/// SYNC, with the optional counter (CiA 301: 1 to 240).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sync {
    pub counter: Option<u8>,
}

impl Sync {
    pub fn encode(&self) -> Frame {
        match self.counter {
            Some(c) => frame(cob::SYNC, &[c]),
            None => frame(cob::SYNC, &[]),
        }
    }

    fn from_data(data: &[u8]) -> Result<Self, DecodeError> {
        match data {
            [] => Ok(Self { counter: None }),
            [c @ 1..=240] => Ok(Self { counter: Some(*c) }),
            [c] => Err(DecodeError::SyncCounter(*c)),
            _ => Err(DecodeError::Length {
                what: "a SYNC",
                expected: "0 or 1",
                got: data.len(),
            }),
        }
    }
}

/// An emergency message: error code (CiA 301 / 402), error register (0x1001), vendor data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emcy {
    pub node: NodeId,
    pub code: u16,
    pub register: u8,
    pub vendor: [u8; 5],
}

/// Whether an EMCY error code (CiA 301 / CiA 402) is a warning: the drive goes on and the
/// statusword says whether it faulted. Temperature (0x4xxx), CAN overrun (0x8110), error
/// passive (0x8120), recovered from bus off (0x8140), unexpected SYNC length (0x8240) and
/// the device-specific codes (0xFFxx). Every other code is a fault, 0x0000 the all-clear.
pub fn emcy_is_warning(code: u16) -> bool {
    matches!(
        code,
        0x4000..=0x4FFF | 0x8110 | 0x8120 | 0x8140 | 0x8240 | 0xFF00..=0xFFFF
    )
}

impl Emcy {
    pub fn encode(&self) -> Frame {
        let c = self.code.to_le_bytes();
        let v = self.vendor;
        frame(
            node_cob(cob::EMCY, self.node),
            &[c[0], c[1], self.register, v[0], v[1], v[2], v[3], v[4]],
        )
    }

    fn from_data(node: NodeId, data: &[u8]) -> Result<Self, DecodeError> {
        let d = exact(data, 8, "an EMCY", "8")?;
        Ok(Self {
            node,
            code: u16::from_le_bytes([d[0], d[1]]),
            register: d[2],
            vendor: [d[3], d[4], d[5], d[6], d[7]],
        })
    }
}

/// NMT states as a heartbeat reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    BootUp = 0x00,
    Stopped = 0x04,
    Operational = 0x05,
    PreOperational = 0x7F,
}

/// A heartbeat (or, with [`NmtState::BootUp`], the boot-up message).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    pub node: NodeId,
    pub state: NmtState,
}

impl Heartbeat {
    pub fn encode(&self) -> Frame {
        frame(node_cob(cob::HEARTBEAT, self.node), &[self.state as u8])
    }

    fn from_data(node: NodeId, data: &[u8]) -> Result<Self, DecodeError> {
        let d = exact(data, 1, "a heartbeat", "1")?;
        let state = match d[0] {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            other => return Err(DecodeError::UnknownNmtState(other)),
        };
        Ok(Self { node, state })
    }
}

/// An object address in the object dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Address {
    pub index: u16,
    pub sub: u8,
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#06x}:{:02x}", self.index, self.sub)
    }
}

/// Up to four bytes of an expedited transfer, little endian.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expedited {
    bytes: [u8; 4],
    len: u8,
}

impl Expedited {
    /// The low `len` bytes of `value` (1 to 4; other lengths are clamped). The unused
    /// bytes are zero, as CiA 301 asks of a sender.
    pub fn new(value: u32, len: u8) -> Self {
        let len = len.clamp(1, 4);
        let mut bytes = value.to_le_bytes();
        bytes[usize::from(len)..].fill(0);
        Self { bytes, len }
    }

    /// Number of bytes, 1 to 4.
    pub fn size(&self) -> u8 {
        self.len
    }

    /// The value, zero-extended.
    pub fn value(&self) -> u32 {
        u32::from_le_bytes(self.bytes)
    }

    /// Its bytes, as sent.
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

/// The SDO abort codes of CiA 301 that nerve's master and drives use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct AbortCode(pub u32);

impl AbortCode {
    pub const TIMEOUT: Self = Self(0x0504_0000);
    pub const UNKNOWN_COMMAND: Self = Self(0x0504_0001);
    pub const TOGGLE_NOT_ALTERNATED: Self = Self(0x0503_0000);
    pub const UNSUPPORTED_ACCESS: Self = Self(0x0601_0000);
    pub const WRITE_ONLY: Self = Self(0x0601_0001);
    pub const READ_ONLY: Self = Self(0x0601_0002);
    pub const NO_OBJECT: Self = Self(0x0602_0000);
    pub const NOT_MAPPABLE: Self = Self(0x0604_0041);
    pub const PDO_TOO_LONG: Self = Self(0x0604_0042);
    pub const LENGTH_MISMATCH: Self = Self(0x0607_0010);
    pub const NO_SUB_INDEX: Self = Self(0x0609_0011);
    pub const VALUE_RANGE: Self = Self(0x0609_0030);
    pub const GENERAL: Self = Self(0x0800_0000);
    pub const DEVICE_STATE: Self = Self(0x0800_0022);
    /// "Data cannot be transferred or stored because of local control."
    pub const LOCAL_CONTROL: Self = Self(0x0800_0021);

    /// A refusal for now, not for good: the drive's present state (a brake releasing, a
    /// commutation search, a local panel) keeps it from the transfer.
    pub fn is_busy(self) -> bool {
        self == Self::DEVICE_STATE || self == Self::LOCAL_CONTROL
    }

    /// CiA 301's text for the code, or "" for one it does not list here.
    pub fn description(self) -> &'static str {
        match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "client/server command specifier not valid or unknown",
            0x0504_0005 => "out of memory",
            0x0601_0000 => "unsupported access to an object",
            0x0601_0001 => "attempt to read a write only object",
            0x0601_0002 => "attempt to write a read only object",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0604_0041 => "object cannot be mapped to the PDO",
            0x0604_0042 => {
                "the number and length of the objects to be mapped would exceed PDO length"
            }
            0x0604_0043 => "general parameter incompatibility",
            0x0606_0000 => "access failed due to a hardware error",
            0x0607_0010 => "data type does not match, length of service parameter does not match",
            0x0607_0012 => "data type does not match, length of service parameter too high",
            0x0607_0013 => "data type does not match, length of service parameter too low",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "value range of parameter exceeded",
            0x0609_0031 => "value of parameter written too high",
            0x0609_0032 => "value of parameter written too low",
            0x0800_0000 => "general error",
            0x0800_0020 => "data cannot be transferred or stored to the application",
            0x0800_0021 => "data cannot be transferred or stored because of local control",
            0x0800_0022 => {
                "data cannot be transferred or stored because of the present device state"
            }
            _ => "",
        }
    }
}

impl fmt::Display for AbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.description() {
            "" => write!(f, "{:#010x}", self.0),
            text => write!(f, "{:#010x} ({text})", self.0),
        }
    }
}

/// What an SDO client (the master) sends to a server (a drive), on 0x600 + node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoRequest {
    /// Expedited download (write) of 1 to 4 bytes; without `size_indicated` (command 0x22)
    /// the server takes the object's own size.
    Download {
        at: Address,
        data: Expedited,
        size_indicated: bool,
    },
    /// Upload (read) request.
    Upload {
        at: Address,
    },
    /// The next segment of a segmented upload (CiA 301 7.2.4.3.5); `toggle` alternates,
    /// starting clear.
    UploadSegment {
        toggle: bool,
    },
    Abort {
        at: Address,
        code: AbortCode,
    },
}

/// What an SDO server (a drive) answers, on 0x580 + node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoResponse {
    /// The write was done.
    Download {
        at: Address,
    },
    /// The value read, expedited.
    Upload {
        at: Address,
        data: Expedited,
    },
    /// A segmented upload begins: the value is longer than 4 bytes (its size, when the
    /// server says), and comes in [`SdoResponse::UploadSegment`]s.
    UploadInitiated {
        at: Address,
        size: Option<u32>,
    },
    /// Up to 7 bytes of a segmented upload; `last` ends it. It names no object: it belongs
    /// to the transfer under way.
    UploadSegment {
        toggle: bool,
        data: [u8; 7],
        len: u8,
        last: bool,
    },
    Abort {
        at: Address,
        code: AbortCode,
    },
}

impl SdoResponse {
    /// The object the response is about; None for a segment (the transfer under way's).
    pub fn address(&self) -> Option<Address> {
        match *self {
            Self::Download { at }
            | Self::Upload { at, .. }
            | Self::UploadInitiated { at, .. }
            | Self::Abort { at, .. } => Some(at),
            Self::UploadSegment { .. } => None,
        }
    }
}

fn sdo_frame(cob_id: u16, command: u8, at: Address, data: [u8; 4]) -> Frame {
    let i = at.index.to_le_bytes();
    frame(
        cob_id,
        &[
            command, i[0], i[1], at.sub, data[0], data[1], data[2], data[3],
        ],
    )
}

/// An SDO frame's command byte, address and data bytes; SDO frames are always 8 bytes.
fn sdo_fields(data: &[u8]) -> Result<(u8, Address, [u8; 4]), DecodeError> {
    let d = exact(data, 8, "an SDO", "8")?;
    Ok((
        d[0],
        Address {
            index: u16::from_le_bytes([d[1], d[2]]),
            sub: d[3],
        },
        [d[4], d[5], d[6], d[7]],
    ))
}

/// Command byte of an expedited transfer: `base` | n << 2 | e | s, n = 4 - len.
fn expedited_command(base: u8, data: &Expedited) -> u8 {
    base | (4 - data.len) << 2 | 0x03
}

/// The data of an expedited transfer from its command byte, if it is one.
fn expedited_data(command: u8, bytes: [u8; 4]) -> Option<(Expedited, bool)> {
    if command & 0x02 == 0 {
        return None;
    }
    let size_indicated = command & 0x01 != 0;
    let len = if size_indicated {
        4 - (command >> 2 & 0x03)
    } else {
        4
    };
    Some((
        Expedited::new(u32::from_le_bytes(bytes), len),
        size_indicated,
    ))
}

impl SdoRequest {
    pub fn encode(&self, node: NodeId) -> Frame {
        let cob_id = node_cob(cob::SDO_REQUEST, node);
        match *self {
            Self::Download {
                at,
                data,
                size_indicated,
            } => {
                let command = if size_indicated {
                    expedited_command(0x20, &data)
                } else {
                    0x22
                };
                sdo_frame(cob_id, command, at, data.bytes)
            }
            Self::Upload { at } => sdo_frame(cob_id, 0x40, at, [0; 4]),
            Self::UploadSegment { toggle } => {
                frame(cob_id, &[0x60 | u8::from(toggle) << 4, 0, 0, 0, 0, 0, 0, 0])
            }
            Self::Abort { at, code } => sdo_frame(cob_id, 0x80, at, code.0.to_le_bytes()),
        }
    }

    fn from_data(data: &[u8]) -> Result<Self, DecodeError> {
        let (command, at, bytes) = sdo_fields(data)?;
        if command & 0xEF == 0x60 {
            return Ok(Self::UploadSegment {
                toggle: command & 0x10 != 0,
            });
        }
        let unsupported = DecodeError::SdoCommand {
            command,
            index: at.index,
            sub: at.sub,
        };
        match command >> 5 {
            1 => {
                let (data, size_indicated) = expedited_data(command, bytes).ok_or(unsupported)?;
                Ok(Self::Download {
                    at,
                    data,
                    size_indicated,
                })
            }
            2 if command == 0x40 => Ok(Self::Upload { at }),
            4 if command == 0x80 => Ok(Self::Abort {
                at,
                code: AbortCode(u32::from_le_bytes(bytes)),
            }),
            _ => Err(unsupported),
        }
    }
}

impl SdoResponse {
    pub fn encode(&self, node: NodeId) -> Frame {
        let cob_id = node_cob(cob::SDO_RESPONSE, node);
        match *self {
            Self::Download { at } => sdo_frame(cob_id, 0x60, at, [0; 4]),
            Self::Upload { at, data } => {
                sdo_frame(cob_id, expedited_command(0x40, &data), at, data.bytes)
            }
            Self::UploadInitiated { at, size } => match size {
                Some(n) => sdo_frame(cob_id, 0x41, at, n.to_le_bytes()),
                None => sdo_frame(cob_id, 0x40, at, [0; 4]),
            },
            Self::UploadSegment {
                toggle,
                data,
                len,
                last,
            } => {
                let len = len.min(7);
                let command = u8::from(toggle) << 4 | (7 - len) << 1 | u8::from(last);
                let mut bytes = [0u8; 8];
                bytes[0] = command;
                bytes[1..1 + usize::from(len)].copy_from_slice(&data[..usize::from(len)]);
                frame(cob_id, &bytes)
            }
            Self::Abort { at, code } => sdo_frame(cob_id, 0x80, at, code.0.to_le_bytes()),
        }
    }

    fn from_data(data: &[u8]) -> Result<Self, DecodeError> {
        let (command, at, bytes) = sdo_fields(data)?;
        let unsupported = DecodeError::SdoCommand {
            command,
            index: at.index,
            sub: at.sub,
        };
        match command >> 5 {
            0 => {
                let d = exact(data, 8, "an SDO", "8")?;
                let mut segment = [0u8; 7];
                segment.copy_from_slice(&d[1..8]);
                Ok(Self::UploadSegment {
                    toggle: command & 0x10 != 0,
                    data: segment,
                    len: 7 - (command >> 1 & 0x07),
                    last: command & 0x01 != 0,
                })
            }
            3 if command == 0x60 => Ok(Self::Download { at }),
            2 if command & 0x02 == 0 => Ok(Self::UploadInitiated {
                at,
                size: (command & 0x01 != 0).then(|| u32::from_le_bytes(bytes)),
            }),
            2 => {
                let (data, _) = expedited_data(command, bytes).ok_or(unsupported)?;
                Ok(Self::Upload { at, data })
            }
            4 if command == 0x80 => Ok(Self::Abort {
                at,
                code: AbortCode(u32::from_le_bytes(bytes)),
            }),
            _ => Err(unsupported),
        }
    }
}

/// A PDO's payload: the mapped objects, little endian, in mapping order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoData {
    bytes: [u8; 8],
    len: u8,
}

impl PdoData {
    pub fn new(data: &[u8]) -> Self {
        let mut bytes = [0; 8];
        let len = data.len().min(8);
        bytes[..len].copy_from_slice(&data[..len]);
        Self {
            bytes,
            len: len as u8,
        }
    }

    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..self.len as usize]
    }

    /// This payload on `cob_id` (its low 11 bits).
    pub fn encode(&self, cob_id: u16) -> Frame {
        frame(cob_id & 0x7FF, self.as_slice())
    }
}

/// Where the objects of a PDO the cell uses sit in its frames: the byte offset of each
/// entry the cell needs (in the order of its mapping in [`crate::objects`]) and the frame's
/// length. nerve's own mappings pack them in that order; a drive whose mapping is static
/// may hold them in another, and a TPDO may carry more objects beside them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoLayout {
    offsets: [u8; 8],
    len: u8,
}

impl PdoLayout {
    /// `needed` mapped as it is, each entry after the last (at most 8 entries, 64 bits).
    pub const fn packed(needed: &[u32]) -> Self {
        let mut offsets = [0u8; 8];
        let mut at = 0u8;
        let mut i = 0;
        while i < needed.len() {
            offsets[i] = at;
            at += (needed[i] & 0xFF) as u8 / 8;
            i += 1;
        }
        Self { offsets, len: at }
    }

    /// Where `needed`'s entries sit in `mapping` (a drive's, read back): each entry there
    /// once, on a byte boundary, the whole at most 8 bytes. `None` otherwise.
    pub fn find(needed: &[u32], mapping: &[u32]) -> Option<Self> {
        if needed.len() > 8 || mapping.len() > 8 {
            return None;
        }
        let mut starts = [0u32; 8];
        let mut bits = 0u32;
        for (i, e) in mapping.iter().enumerate() {
            starts[i] = bits;
            bits += e & 0xFF;
        }
        if bits > 64 {
            return None;
        }
        let mut offsets = [0u8; 8];
        for (i, n) in needed.iter().enumerate() {
            let mut found = mapping.iter().enumerate().filter(|(_, e)| *e == n);
            let (at, _) = found.next()?;
            if found.next().is_some() || starts[at] % 8 != 0 {
                return None;
            }
            offsets[i] = (starts[at] / 8) as u8;
        }
        Some(Self {
            offsets,
            len: bits.div_ceil(8) as u8,
        })
    }

    /// The byte offset of the `i`th entry the cell needs.
    pub fn offset(&self, i: usize) -> usize {
        usize::from(self.offsets[i])
    }

    /// The frame's length, bytes.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn checked<'a>(&self, data: &'a [u8], what: &'static str) -> Result<&'a [u8], DecodeError> {
        if data.len() == self.len() {
            Ok(data)
        } else {
            Err(DecodeError::MappedLength {
                what,
                expected: self.len,
                got: data.len(),
            })
        }
    }
}

fn u16_at(d: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([d[at], d[at + 1]])
}

fn i32_at(d: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

/// The master's receive PDO 1 of each drive in CST: controlword and target torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rpdo1 {
    pub controlword: u16,
    /// Per mille of the motor rated torque (0x6076).
    pub target_torque: i16,
}

impl Rpdo1 {
    pub fn encode(&self, node: NodeId) -> Frame {
        let c = self.controlword.to_le_bytes();
        let t = self.target_torque.to_le_bytes();
        frame(node_cob(cob::RPDO[0], node), &[c[0], c[1], t[0], t[1]])
    }

    pub fn from_data(data: &[u8]) -> Result<Self, DecodeError> {
        let d = exact(data, 4, "RPDO1 (controlword, target torque)", "4")?;
        Ok(Self {
            controlword: u16::from_le_bytes([d[0], d[1]]),
            target_torque: i16::from_le_bytes([d[2], d[3]]),
        })
    }

    /// As [`Rpdo1::encode`], in a drive's own order of the two (`layout` of
    /// [`crate::objects::RPDO1_MAPPING`], which carries nothing else).
    pub fn encode_in(&self, node: NodeId, layout: &PdoLayout) -> Frame {
        let mut bytes = [0u8; 8];
        let (c, t) = (layout.offset(0), layout.offset(1));
        bytes[c..c + 2].copy_from_slice(&self.controlword.to_le_bytes());
        bytes[t..t + 2].copy_from_slice(&self.target_torque.to_le_bytes());
        frame(node_cob(cob::RPDO[0], node), &bytes[..layout.len()])
    }
}

/// Transmit PDO 1 of each drive: statusword, position actual, torque actual.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tpdo1 {
    pub statusword: u16,
    /// Increments (0x6064).
    pub position: i32,
    /// Per mille of the motor rated torque (0x6077).
    pub torque: i16,
}

impl Tpdo1 {
    pub fn encode(&self, node: NodeId) -> Frame {
        let s = self.statusword.to_le_bytes();
        let p = self.position.to_le_bytes();
        let t = self.torque.to_le_bytes();
        frame(
            node_cob(cob::TPDO[0], node),
            &[s[0], s[1], p[0], p[1], p[2], p[3], t[0], t[1]],
        )
    }

    pub fn from_data(data: &[u8]) -> Result<Self, DecodeError> {
        let d = exact(data, 8, "TPDO1 (statusword, position, torque)", "8")?;
        Ok(Self {
            statusword: u16::from_le_bytes([d[0], d[1]]),
            position: i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
            torque: i16::from_le_bytes([d[6], d[7]]),
        })
    }

    /// From a drive's own layout of [`crate::objects::TPDO1_MAPPING`].
    pub fn from_layout(data: &[u8], layout: &PdoLayout) -> Result<Self, DecodeError> {
        let d = layout.checked(data, "TPDO1 (statusword, position, torque)")?;
        Ok(Self {
            statusword: u16_at(d, layout.offset(0)),
            position: i32_at(d, layout.offset(1)),
            torque: u16_at(d, layout.offset(2)) as i16,
        })
    }
}

/// Transmit PDO 2 of each drive: velocity actual.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tpdo2 {
    /// Increments per second (0x606C).
    pub velocity: i32,
}

impl Tpdo2 {
    pub fn encode(&self, node: NodeId) -> Frame {
        frame(node_cob(cob::TPDO[1], node), &self.velocity.to_le_bytes())
    }

    pub fn from_data(data: &[u8]) -> Result<Self, DecodeError> {
        let d = exact(data, 4, "TPDO2 (velocity)", "4")?;
        Ok(Self {
            velocity: i32::from_le_bytes([d[0], d[1], d[2], d[3]]),
        })
    }

    /// From a drive's own layout of [`crate::objects::TPDO2_MAPPING`].
    pub fn from_layout(data: &[u8], layout: &PdoLayout) -> Result<Self, DecodeError> {
        let d = layout.checked(data, "TPDO2 (velocity)")?;
        Ok(Self {
            velocity: i32_at(d, layout.offset(0)),
        })
    }
}

/// Any frame of the predefined connection set, sorted by COB-ID. PDOs carry their number
/// (1 to 4) and raw payload, since their content depends on the mapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    Nmt(Nmt),
    Sync(Sync),
    Emcy(Emcy),
    Tpdo {
        number: u8,
        node: NodeId,
        data: PdoData,
    },
    Rpdo {
        number: u8,
        node: NodeId,
        data: PdoData,
    },
    SdoRequest {
        node: NodeId,
        request: SdoRequest,
    },
    SdoResponse {
        node: NodeId,
        response: SdoResponse,
    },
    Heartbeat(Heartbeat),
}

impl Message {
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let (cob_id, data) = data_of(frame)?;
        if cob_id == cob::NMT {
            return Nmt::from_data(data).map(Self::Nmt);
        }
        if cob_id == cob::SYNC {
            return Sync::from_data(data).map(Self::Sync);
        }
        let (function, node) = split_cob(cob_id);
        let node = NodeId::new(node).map_err(|_| DecodeError::UnknownCobId(cob_id))?;
        Ok(match function {
            cob::EMCY => Self::Emcy(Emcy::from_data(node, data)?),
            cob::SDO_REQUEST => Self::SdoRequest {
                node,
                request: SdoRequest::from_data(data)?,
            },
            cob::SDO_RESPONSE => Self::SdoResponse {
                node,
                response: SdoResponse::from_data(data)?,
            },
            cob::HEARTBEAT => Self::Heartbeat(Heartbeat::from_data(node, data)?),
            f => {
                let pdo = |bases: [u16; 4]| bases.iter().position(|&b| b == f);
                if let Some(n) = pdo(cob::TPDO) {
                    Self::Tpdo {
                        number: n as u8 + 1,
                        node,
                        data: PdoData::new(data),
                    }
                } else if let Some(n) = pdo(cob::RPDO) {
                    Self::Rpdo {
                        number: n as u8 + 1,
                        node,
                        data: PdoData::new(data),
                    }
                } else {
                    return Err(DecodeError::UnknownCobId(cob_id));
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::{RPDO1_MAPPING, TPDO1_MAPPING, mapping};

    #[test]
    fn a_layout_finds_the_cells_objects_in_any_order_and_refuses_what_it_cannot_read() {
        let packed = PdoLayout::packed(&TPDO1_MAPPING);
        assert_eq!(
            (
                packed.offset(0),
                packed.offset(1),
                packed.offset(2),
                packed.len()
            ),
            (0, 2, 6, 8)
        );
        assert_eq!(
            PdoLayout::find(&TPDO1_MAPPING, &TPDO1_MAPPING),
            Some(packed)
        );
        // Position, torque, statusword.
        let [s, p, t] = TPDO1_MAPPING;
        let other = PdoLayout::find(&TPDO1_MAPPING, &[p, t, s]).unwrap();
        assert_eq!(
            (other.offset(0), other.offset(1), other.offset(2)),
            (6, 0, 4)
        );
        // With an object the cell does not use beside them (8 bits of digital inputs).
        let extra = mapping(
            crate::codec::Address {
                index: 0x60FD,
                sub: 0,
            },
            8,
        );
        let velocity = crate::objects::TPDO2_MAPPING[0];
        let l = PdoLayout::find(&[velocity], &[extra, velocity]).unwrap();
        assert_eq!((l.offset(0), l.len()), (1, 5));
        // Missing, twice, off a byte boundary, over 8 bytes.
        assert_eq!(PdoLayout::find(&TPDO1_MAPPING, &[s, p]), None);
        assert_eq!(PdoLayout::find(&[velocity], &[velocity, velocity]), None);
        let nibble = mapping(
            crate::codec::Address {
                index: 0x2000,
                sub: 1,
            },
            4,
        );
        assert_eq!(PdoLayout::find(&[velocity], &[nibble, velocity]), None);
        assert_eq!(PdoLayout::find(&TPDO1_MAPPING, &[s, p, t, p]), None);
        assert_eq!(PdoLayout::find(&[velocity], &[p, p, velocity]), None);
    }

    #[test]
    fn pdos_read_and_write_by_their_layout() {
        let node = NodeId::new(3).unwrap();
        let t = Tpdo1 {
            statusword: 0x1237,
            position: -123_456,
            torque: -42,
        };
        let Frame::Data(f) = t.encode(node) else {
            unreachable!()
        };
        let packed = PdoLayout::packed(&TPDO1_MAPPING);
        assert_eq!(Tpdo1::from_layout(f.data(), &packed), Ok(t));
        // The same values as a drive mapping position, torque, statusword sends them.
        let [s, p, q] = TPDO1_MAPPING;
        let other = PdoLayout::find(&TPDO1_MAPPING, &[p, q, s]).unwrap();
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&t.position.to_le_bytes());
        bytes.extend_from_slice(&t.torque.to_le_bytes());
        bytes.extend_from_slice(&t.statusword.to_le_bytes());
        assert_eq!(Tpdo1::from_layout(&bytes, &other), Ok(t));
        assert!(matches!(
            Tpdo1::from_layout(&bytes[..7], &other),
            Err(DecodeError::MappedLength {
                expected: 8,
                got: 7,
                ..
            })
        ));
        // RPDO1 with target torque first.
        let [c, tq] = RPDO1_MAPPING;
        let swapped = PdoLayout::find(&RPDO1_MAPPING, &[tq, c]).unwrap();
        let r = Rpdo1 {
            controlword: 0x000F,
            target_torque: -300,
        };
        let Frame::Data(f) = r.encode_in(node, &swapped) else {
            unreachable!()
        };
        assert_eq!(f.data(), &[0xD4, 0xFE, 0x0F, 0x00]);
        let Frame::Data(own) = r.encode_in(node, &PdoLayout::packed(&RPDO1_MAPPING)) else {
            unreachable!()
        };
        assert_eq!(Frame::Data(own), r.encode(node));
    }
}
