//! Classic CAN frames (CAN 2.0A/B): data, remote and error frames. Every constructor
//! validates and returns an error; a value of these types is always a frame a bus can carry.

use std::fmt;

/// Largest 11-bit identifier.
pub const STANDARD_ID_MAX: u32 = 0x7FF;
/// Largest 29-bit identifier.
pub const EXTENDED_ID_MAX: u32 = 0x1FFF_FFFF;
/// Largest data length code of a classic CAN frame.
pub const DLC_MAX: u8 = 8;

/// Why a frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    StandardIdOutOfRange(u32),
    ExtendedIdOutOfRange(u32),
    DataTooLong(usize),
    DlcOutOfRange(u8),
    ErrorClassOutOfRange(u32),
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::StandardIdOutOfRange(id) => {
                write!(
                    f,
                    "standard CAN id {id:#x} exceeds 11 bits (max {STANDARD_ID_MAX:#x})"
                )
            }
            Self::ExtendedIdOutOfRange(id) => {
                write!(
                    f,
                    "extended CAN id {id:#x} exceeds 29 bits (max {EXTENDED_ID_MAX:#x})"
                )
            }
            Self::DataTooLong(len) => {
                write!(
                    f,
                    "{len} data bytes do not fit a classic CAN frame (max {DLC_MAX})"
                )
            }
            Self::DlcOutOfRange(dlc) => {
                write!(
                    f,
                    "dlc {dlc} is out of range for a classic CAN frame (0..={DLC_MAX})"
                )
            }
            Self::ErrorClassOutOfRange(class) => {
                write!(f, "error class {class:#x} exceeds the 29-bit error mask")
            }
        }
    }
}

impl std::error::Error for FrameError {}

/// An 11-bit (standard) or 29-bit (extended) identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CanId {
    raw: u32,
    extended: bool,
}

impl CanId {
    pub const fn standard(raw: u16) -> Result<Self, FrameError> {
        if raw as u32 > STANDARD_ID_MAX {
            return Err(FrameError::StandardIdOutOfRange(raw as u32));
        }
        Ok(Self {
            raw: raw as u32,
            extended: false,
        })
    }

    pub const fn extended(raw: u32) -> Result<Self, FrameError> {
        if raw > EXTENDED_ID_MAX {
            return Err(FrameError::ExtendedIdOutOfRange(raw));
        }
        Ok(Self {
            raw,
            extended: true,
        })
    }

    /// `standard` or `extended` by flag, as wire formats carry it.
    pub const fn new(raw: u32, extended: bool) -> Result<Self, FrameError> {
        if extended {
            Self::extended(raw)
        } else if raw > STANDARD_ID_MAX {
            Err(FrameError::StandardIdOutOfRange(raw))
        } else {
            Ok(Self {
                raw,
                extended: false,
            })
        }
    }

    pub const fn raw(self) -> u32 {
        self.raw
    }

    pub const fn is_extended(self) -> bool {
        self.extended
    }
}

impl fmt::Display for CanId {
    /// candump style: 3 hex digits for standard ids, 8 for extended ones.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.extended {
            write!(f, "{:08X}", self.raw)
        } else {
            write!(f, "{:03X}", self.raw)
        }
    }
}

/// A data frame: an id and 0 to 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DataFrame {
    id: CanId,
    len: u8,
    data: [u8; 8],
}

impl DataFrame {
    pub fn new(id: CanId, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > DLC_MAX as usize {
            return Err(FrameError::DataTooLong(data.len()));
        }
        let mut bytes = [0; 8];
        bytes[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: bytes,
        })
    }

    pub fn id(&self) -> CanId {
        self.id
    }

    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    pub fn dlc(&self) -> u8 {
        self.len
    }
}

/// A remote frame: an id and the data length code it requests, no data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RemoteFrame {
    id: CanId,
    dlc: u8,
}

impl RemoteFrame {
    pub fn new(id: CanId, dlc: u8) -> Result<Self, FrameError> {
        if dlc > DLC_MAX {
            return Err(FrameError::DlcOutOfRange(dlc));
        }
        Ok(Self { id, dlc })
    }

    pub fn id(&self) -> CanId {
        self.id
    }

    pub fn dlc(&self) -> u8 {
        self.dlc
    }
}

/// The error classes SocketCAN reports in an error frame's id (linux/can/error.h).
pub mod error_class {
    pub const TX_TIMEOUT: u32 = 0x001;
    pub const LOST_ARBITRATION: u32 = 0x002;
    /// Controller problems; details in data byte 1 (see [`super::controller_status`]).
    pub const CONTROLLER: u32 = 0x004;
    pub const PROTOCOL: u32 = 0x008;
    pub const TRANSCEIVER: u32 = 0x010;
    pub const NO_ACK: u32 = 0x020;
    pub const BUS_OFF: u32 = 0x040;
    pub const BUS_ERROR: u32 = 0x080;
    pub const RESTARTED: u32 = 0x100;
    pub const COUNTERS: u32 = 0x200;
}

/// Data byte 1 of a [`error_class::CONTROLLER`] error frame.
pub mod controller_status {
    pub const RX_OVERFLOW: u8 = 0x01;
    pub const TX_OVERFLOW: u8 = 0x02;
    pub const RX_WARNING: u8 = 0x04;
    pub const TX_WARNING: u8 = 0x08;
    pub const RX_PASSIVE: u8 = 0x10;
    pub const TX_PASSIVE: u8 = 0x20;
    pub const ACTIVE: u8 = 0x40;
}

/// An error frame as SocketCAN delivers it: the error classes and 8 bytes of detail.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ErrorFrame {
    class: u32,
    data: [u8; 8],
}

impl ErrorFrame {
    /// `class` is a combination of [`error_class`] bits; `data` the detail bytes.
    pub fn new(class: u32, data: [u8; 8]) -> Result<Self, FrameError> {
        if class > EXTENDED_ID_MAX {
            return Err(FrameError::ErrorClassOutOfRange(class));
        }
        Ok(Self { class, data })
    }

    pub fn class(&self) -> u32 {
        self.class
    }

    pub fn data(&self) -> &[u8; 8] {
        &self.data
    }

    pub fn is_bus_off(&self) -> bool {
        self.class & error_class::BUS_OFF != 0
    }

    /// The controller went error-passive on receive or transmit.
    pub fn is_error_passive(&self) -> bool {
        self.class & error_class::CONTROLLER != 0
            && self.data[1] & (controller_status::RX_PASSIVE | controller_status::TX_PASSIVE) != 0
    }
}

/// Any classic CAN frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Frame {
    Data(DataFrame),
    Remote(RemoteFrame),
    Error(ErrorFrame),
}

impl Frame {
    /// A data frame.
    pub fn data(id: CanId, data: &[u8]) -> Result<Self, FrameError> {
        DataFrame::new(id, data).map(Self::Data)
    }

    /// A remote frame.
    pub fn remote(id: CanId, dlc: u8) -> Result<Self, FrameError> {
        RemoteFrame::new(id, dlc).map(Self::Remote)
    }

    /// The id of a data or remote frame; error frames have none.
    pub fn id(&self) -> Option<CanId> {
        match self {
            Self::Data(f) => Some(f.id()),
            Self::Remote(f) => Some(f.id()),
            Self::Error(_) => None,
        }
    }

    /// The data length code: data length, requested length, or 8 for an error frame.
    pub fn dlc(&self) -> u8 {
        match self {
            Self::Data(f) => f.dlc(),
            Self::Remote(f) => f.dlc(),
            Self::Error(_) => DLC_MAX,
        }
    }

    /// The bytes the frame carries: none for a remote frame, the 8 detail bytes of an
    /// error frame.
    pub fn payload(&self) -> &[u8] {
        match self {
            Self::Data(f) => f.data(),
            Self::Remote(_) => &[],
            Self::Error(f) => f.data(),
        }
    }

    pub fn as_data(&self) -> Option<&DataFrame> {
        match self {
            Self::Data(f) => Some(f),
            _ => None,
        }
    }
}

impl From<DataFrame> for Frame {
    fn from(f: DataFrame) -> Self {
        Self::Data(f)
    }
}

impl From<RemoteFrame> for Frame {
    fn from(f: RemoteFrame) -> Self {
        Self::Remote(f)
    }
}

impl From<ErrorFrame> for Frame {
    fn from(f: ErrorFrame) -> Self {
        Self::Error(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_range_checked() {
        assert!(CanId::standard(0x7FF).is_ok());
        assert_eq!(
            CanId::standard(0x800),
            Err(FrameError::StandardIdOutOfRange(0x800))
        );
        assert!(CanId::extended(EXTENDED_ID_MAX).is_ok());
        assert_eq!(
            CanId::extended(0x2000_0000),
            Err(FrameError::ExtendedIdOutOfRange(0x2000_0000))
        );
        assert_eq!(
            CanId::new(0x800, false),
            Err(FrameError::StandardIdOutOfRange(0x800))
        );
        assert!(CanId::new(0x800, true).unwrap().is_extended());
    }

    #[test]
    fn lengths_are_checked() {
        let id = CanId::standard(0x181).unwrap();
        assert_eq!(DataFrame::new(id, &[0; 9]), Err(FrameError::DataTooLong(9)));
        assert_eq!(DataFrame::new(id, &[1, 2, 3]).unwrap().data(), &[1, 2, 3]);
        assert_eq!(RemoteFrame::new(id, 9), Err(FrameError::DlcOutOfRange(9)));
        assert_eq!(
            ErrorFrame::new(0x2000_0000, [0; 8]),
            Err(FrameError::ErrorClassOutOfRange(0x2000_0000))
        );
    }

    #[test]
    fn error_frame_helpers_read_the_socketcan_bits() {
        let bus_off = ErrorFrame::new(error_class::BUS_OFF, [0; 8]).unwrap();
        assert!(bus_off.is_bus_off() && !bus_off.is_error_passive());
        let mut data = [0; 8];
        data[1] = controller_status::TX_PASSIVE;
        let passive = ErrorFrame::new(error_class::CONTROLLER, data).unwrap();
        assert!(passive.is_error_passive() && !passive.is_bus_off());
    }

    #[test]
    fn ids_display_like_candump() {
        assert_eq!(CanId::standard(0x81).unwrap().to_string(), "081");
        assert_eq!(CanId::extended(0x81).unwrap().to_string(), "00000081");
    }
}
