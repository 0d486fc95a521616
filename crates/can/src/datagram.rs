//! The datagram of python-can's `udp_multicast` interface: one MessagePack map per frame.
//!
//! python-can 4.6 (`can/interfaces/udp_multicast/utils.py`, `pack_message`) writes a map of
//! 11 entries in this order: `timestamp` (float), `arbitration_id` (int), `is_extended_id`,
//! `is_remote_frame`, `is_error_frame` (bool), `channel` (nil or str), `dlc` (int), `data`
//! (bin), `is_fd`, `bitrate_switch`, `error_state_indicator` (bool). Its receiver builds a
//! `can.Message(check=True, **map)` from it, so missing keys take `Message`'s defaults
//! (`is_extended_id` true, `dlc` the data length) and the checks of `Message._check` apply.
//!
//! The schema is fixed and small, so both directions are written out here: encoding into a
//! fixed buffer cannot fail and never allocates; decoding borrows from the datagram and
//! names the key that is wrong.

use std::fmt;

use crate::frame::{CanId, DataFrame, ErrorFrame, Frame, FrameError, RemoteFrame, STANDARD_ID_MAX};

/// The longest datagram [`encode`] writes (an 8-byte data frame with a 29-bit id).
pub const MAX_DATAGRAM_LEN: usize = 164;

/// Why a datagram is not a classic CAN frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DatagramError {
    Truncated,
    TrailingBytes,
    NotAMap,
    /// 0xC1, a marker MessagePack never uses.
    InvalidMarker(u8),
    /// An array, map or extension value: python-can never sends one.
    NestedValue,
    KeyNotString,
    NotUtf8,
    WrongType {
        key: &'static str,
        expected: &'static str,
    },
    OutOfRange {
        key: &'static str,
    },
    Frame(FrameError),
    DlcMismatch {
        dlc: u8,
        len: usize,
    },
    RemoteWithData,
    RemoteAndError,
    /// A CAN FD frame (`is_fd`): valid on the bus, but nerve handles classic CAN only.
    CanFd,
    FdFlagsWithoutFd,
}

impl fmt::Display for DatagramError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated => write!(f, "datagram ends inside a MessagePack value"),
            Self::TrailingBytes => write!(f, "bytes after the MessagePack map"),
            Self::NotAMap => write!(f, "datagram is not a MessagePack map"),
            Self::InvalidMarker(m) => write!(f, "invalid MessagePack marker {m:#04x}"),
            Self::NestedValue => write!(f, "array, map or extension value (python-can sends none)"),
            Self::KeyNotString => write!(f, "map key is not a string"),
            Self::NotUtf8 => write!(f, "string is not UTF-8"),
            Self::WrongType { key, expected } => write!(f, "`{key}` is not {expected}"),
            Self::OutOfRange { key } => write!(f, "`{key}` is out of range"),
            Self::Frame(e) => write!(f, "{e}"),
            Self::DlcMismatch { dlc, len } => {
                write!(f, "dlc {dlc} does not match the {len} data bytes")
            }
            Self::RemoteWithData => write!(f, "remote frame carries data"),
            Self::RemoteAndError => write!(f, "frame is both a remote and an error frame"),
            Self::CanFd => write!(f, "CAN FD frame (classic CAN only)"),
            Self::FdFlagsWithoutFd => {
                write!(
                    f,
                    "bitrate_switch or error_state_indicator set on a classic frame"
                )
            }
        }
    }
}

impl std::error::Error for DatagramError {}

impl From<FrameError> for DatagramError {
    fn from(e: FrameError) -> Self {
        Self::Frame(e)
    }
}

/// Writes `frame` as python-can's datagram into `out`; returns its length.
/// `timestamp_s` fills the `timestamp` entry (python-can receivers replace it with their own
/// receive time).
pub fn encode(frame: &Frame, timestamp_s: f64, out: &mut [u8; MAX_DATAGRAM_LEN]) -> usize {
    let (id, extended) = match frame {
        Frame::Data(f) => (f.id().raw(), f.id().is_extended()),
        Frame::Remote(f) => (f.id().raw(), f.id().is_extended()),
        // python-can's SocketCAN backend reports the error classes as the id, standard
        // unless they need more than 11 bits (its Message check demands that).
        Frame::Error(f) => (f.class(), f.class() > STANDARD_ID_MAX),
    };
    let mut w = Writer { out, len: 0 };
    w.byte(0x80 | 11);
    w.key("timestamp");
    w.byte(0xCB);
    w.bytes(&timestamp_s.to_be_bytes());
    w.key("arbitration_id");
    w.uint(id);
    w.key("is_extended_id");
    w.bool(extended);
    w.key("is_remote_frame");
    w.bool(matches!(frame, Frame::Remote(_)));
    w.key("is_error_frame");
    w.bool(matches!(frame, Frame::Error(_)));
    w.key("channel");
    w.byte(0xC0);
    w.key("dlc");
    w.uint(frame.dlc().into());
    w.key("data");
    w.byte(0xC4);
    w.byte(frame.payload().len() as u8);
    w.bytes(frame.payload());
    w.key("is_fd");
    w.bool(false);
    w.key("bitrate_switch");
    w.bool(false);
    w.key("error_state_indicator");
    w.bool(false);
    w.len
}

struct Writer<'a> {
    out: &'a mut [u8; MAX_DATAGRAM_LEN],
    len: usize,
}

impl Writer<'_> {
    fn byte(&mut self, b: u8) {
        self.out[self.len] = b;
        self.len += 1;
    }

    fn bytes(&mut self, bytes: &[u8]) {
        self.out[self.len..self.len + bytes.len()].copy_from_slice(bytes);
        self.len += bytes.len();
    }

    /// A fixstr: every key is shorter than 32 bytes.
    fn key(&mut self, key: &str) {
        self.byte(0xA0 | key.len() as u8);
        self.bytes(key.as_bytes());
    }

    /// The shortest encoding, as Python's msgpack chooses it.
    fn uint(&mut self, v: u32) {
        if v < 0x80 {
            self.byte(v as u8);
        } else if v <= 0xFF {
            self.byte(0xCC);
            self.byte(v as u8);
        } else if v <= 0xFFFF {
            self.byte(0xCD);
            self.bytes(&(v as u16).to_be_bytes());
        } else {
            self.byte(0xCE);
            self.bytes(&v.to_be_bytes());
        }
    }

    fn bool(&mut self, b: bool) {
        self.byte(if b { 0xC3 } else { 0xC2 });
    }
}

/// Reads a datagram as python-can's receiver would accept it.
pub fn decode(datagram: &[u8]) -> Result<Frame, DatagramError> {
    let mut r = Reader { rest: datagram };
    let entries = r.map_len()?;
    let mut m = Fields::default();
    for _ in 0..entries {
        let Value::Str(key) = r.value()? else {
            return Err(DatagramError::KeyNotString);
        };
        let value = r.value()?;
        match key {
            "timestamp" => match value {
                Value::Float | Value::Int(_) => {}
                _ => return Err(wrong("timestamp", "a number")),
            },
            "arbitration_id" => m.arbitration_id = int_in(value, "arbitration_id", u32::MAX)?,
            "dlc" => m.dlc = Some(int_in(value, "dlc", u8::MAX.into())? as u8),
            "data" => {
                m.data = match value {
                    Value::Bin(b) => b,
                    Value::Nil => &[],
                    _ => return Err(wrong("data", "bytes")),
                }
            }
            "is_extended_id" => m.extended = flag(value, "is_extended_id")?,
            "is_remote_frame" => m.remote = flag(value, "is_remote_frame")?,
            "is_error_frame" => m.error = flag(value, "is_error_frame")?,
            "is_fd" => m.fd = flag(value, "is_fd")?,
            "bitrate_switch" => m.fd_flags |= flag(value, "bitrate_switch")?,
            "error_state_indicator" => m.fd_flags |= flag(value, "error_state_indicator")?,
            // `channel`, `is_rx` and anything newer: informational for a receiver.
            _ => {}
        }
    }
    if !r.rest.is_empty() {
        return Err(DatagramError::TrailingBytes);
    }
    m.frame()
}

/// The entries of the map, with `can.Message`'s defaults.
struct Fields<'a> {
    arbitration_id: u32,
    extended: bool,
    remote: bool,
    error: bool,
    fd: bool,
    fd_flags: bool,
    dlc: Option<u8>,
    data: &'a [u8],
}

impl Default for Fields<'_> {
    fn default() -> Self {
        Self {
            arbitration_id: 0,
            extended: true,
            remote: false,
            error: false,
            fd: false,
            fd_flags: false,
            dlc: None,
            data: &[],
        }
    }
}

impl Fields<'_> {
    fn frame(&self) -> Result<Frame, DatagramError> {
        if self.fd {
            return Err(DatagramError::CanFd);
        }
        if self.fd_flags {
            return Err(DatagramError::FdFlagsWithoutFd);
        }
        if self.error {
            if self.remote {
                return Err(DatagramError::RemoteAndError);
            }
            if self.data.len() > 8 {
                return Err(FrameError::DataTooLong(self.data.len()).into());
            }
            let mut detail = [0; 8];
            detail[..self.data.len()].copy_from_slice(self.data);
            return Ok(ErrorFrame::new(self.arbitration_id, detail)?.into());
        }
        let id = CanId::new(self.arbitration_id, self.extended)?;
        if self.remote {
            if !self.data.is_empty() {
                return Err(DatagramError::RemoteWithData);
            }
            return Ok(RemoteFrame::new(id, self.dlc.unwrap_or(0))?.into());
        }
        if let Some(dlc) = self.dlc
            && usize::from(dlc) != self.data.len()
        {
            return Err(DatagramError::DlcMismatch {
                dlc,
                len: self.data.len(),
            });
        }
        Ok(DataFrame::new(id, self.data)?.into())
    }
}

fn wrong(key: &'static str, expected: &'static str) -> DatagramError {
    DatagramError::WrongType { key, expected }
}

fn flag(value: Value<'_>, key: &'static str) -> Result<bool, DatagramError> {
    match value {
        Value::Bool(b) => Ok(b),
        _ => Err(wrong(key, "a bool")),
    }
}

fn int_in(value: Value<'_>, key: &'static str, max: u32) -> Result<u32, DatagramError> {
    match value {
        Value::Int(v) if (0..=i128::from(max)).contains(&v) => Ok(v as u32),
        Value::Int(_) => Err(DatagramError::OutOfRange { key }),
        _ => Err(wrong(key, "an integer")),
    }
}

/// A scalar MessagePack value, borrowed from the datagram.
#[derive(Debug, Clone, Copy)]
enum Value<'a> {
    Nil,
    Bool(bool),
    Int(i128),
    /// Only the informational `timestamp` is a float: its value is never needed.
    Float,
    Str(&'a str),
    Bin(&'a [u8]),
}

struct Reader<'a> {
    rest: &'a [u8],
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], DatagramError> {
        if self.rest.len() < n {
            return Err(DatagramError::Truncated);
        }
        let (head, tail) = self.rest.split_at(n);
        self.rest = tail;
        Ok(head)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DatagramError> {
        let mut a = [0; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    fn u8(&mut self) -> Result<u8, DatagramError> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<u16, DatagramError> {
        Ok(u16::from_be_bytes(self.array()?))
    }

    fn u32(&mut self) -> Result<u32, DatagramError> {
        Ok(u32::from_be_bytes(self.array()?))
    }

    fn map_len(&mut self) -> Result<usize, DatagramError> {
        match self.u8().map_err(|_| DatagramError::NotAMap)? {
            m @ 0x80..=0x8F => Ok(usize::from(m & 0x0F)),
            0xDE => Ok(self.u16()?.into()),
            0xDF => Ok(self.u32()? as usize),
            _ => Err(DatagramError::NotAMap),
        }
    }

    fn str(&mut self, len: usize) -> Result<Value<'a>, DatagramError> {
        let bytes = self.take(len)?;
        std::str::from_utf8(bytes)
            .map(Value::Str)
            .map_err(|_| DatagramError::NotUtf8)
    }

    fn value(&mut self) -> Result<Value<'a>, DatagramError> {
        let marker = self.u8()?;
        Ok(match marker {
            0x00..=0x7F => Value::Int(marker.into()),
            0xE0..=0xFF => Value::Int((marker as i8).into()),
            0xA0..=0xBF => return self.str(usize::from(marker & 0x1F)),
            0xC0 => Value::Nil,
            0xC2 => Value::Bool(false),
            0xC3 => Value::Bool(true),
            0xC4 => {
                let len = self.u8()?;
                Value::Bin(self.take(len.into())?)
            }
            0xC5 => {
                let len = self.u16()?;
                Value::Bin(self.take(len.into())?)
            }
            0xC6 => {
                let len = self.u32()?;
                Value::Bin(self.take(len as usize)?)
            }
            0xCA => {
                self.take(4)?;
                Value::Float
            }
            0xCB => {
                self.take(8)?;
                Value::Float
            }
            0xCC => Value::Int(self.u8()?.into()),
            0xCD => Value::Int(self.u16()?.into()),
            0xCE => Value::Int(self.u32()?.into()),
            0xCF => Value::Int(u64::from_be_bytes(self.array()?).into()),
            0xD0 => Value::Int(i8::from_be_bytes(self.array()?).into()),
            0xD1 => Value::Int(i16::from_be_bytes(self.array()?).into()),
            0xD2 => Value::Int(i32::from_be_bytes(self.array()?).into()),
            0xD3 => Value::Int(i64::from_be_bytes(self.array()?).into()),
            0xD9 => {
                let len = self.u8()?;
                return self.str(len.into());
            }
            0xDA => {
                let len = self.u16()?;
                return self.str(len.into());
            }
            0xDB => {
                let len = self.u32()?;
                return self.str(len as usize);
            }
            0xC1 => return Err(DatagramError::InvalidMarker(marker)),
            // fixmap, fixarray, array16/32, map16/32, ext and fixext.
            _ => return Err(DatagramError::NestedValue),
        })
    }
}
