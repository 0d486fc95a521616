//! CiA 306 electronic data sheets (EDS) and device configuration files (DCF): what a drive's
//! maker says its object dictionary holds, read before anything is sent to the drive.
//!
//! The format is INI: `[1000]` is an object, `[1018sub1]` a sub-index of one, `[DeviceInfo]`
//! the device, `[DeviceComissioning]` (a DCF's) the node it was configured for. Keys and
//! section names are case-insensitive (CiA 306); numbers are decimal, `0x` hexadecimal or
//! `0` octal, and a value may be `$NODEID+0x180`. [`Eds::parse`] reads the file whole and
//! refuses what it cannot read with the line and the section ([`EdsError`]); the INI layer is
//! a few lines here rather than a crate because every error must name its line, which the
//! INI crates do not keep once a file is read.
//!
//! [`drive_problems`] holds a parsed file against what nerve's master needs of a CiA 402
//! drive in cyclic synchronous torque (the objects, their data types and access, which may
//! be mapped into which PDO direction, the PDOs' records, a static mapping's contents, the
//! bitrate), so a cell whose drive cannot work is refused at load, naming the objects.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use crate::codec::{Address, PdoLayout};
use crate::objects::*;

/// CiA 301 data types (the `DataType` key), by code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct DataType(pub u16);

impl DataType {
    pub const BOOLEAN: Self = Self(0x01);
    pub const INTEGER8: Self = Self(0x02);
    pub const INTEGER16: Self = Self(0x03);
    pub const INTEGER32: Self = Self(0x04);
    pub const UNSIGNED8: Self = Self(0x05);
    pub const UNSIGNED16: Self = Self(0x06);
    pub const UNSIGNED32: Self = Self(0x07);
    pub const REAL32: Self = Self(0x08);
    pub const VISIBLE_STRING: Self = Self(0x09);
    pub const OCTET_STRING: Self = Self(0x0A);
    pub const UNICODE_STRING: Self = Self(0x0B);
    pub const DOMAIN: Self = Self(0x0F);
    pub const REAL64: Self = Self(0x11);
    pub const INTEGER64: Self = Self(0x15);
    pub const UNSIGNED64: Self = Self(0x1B);

    /// Its name in CiA 301.
    pub fn name(self) -> &'static str {
        match self.0 {
            0x01 => "BOOLEAN",
            0x02 => "INTEGER8",
            0x03 => "INTEGER16",
            0x04 => "INTEGER32",
            0x05 => "UNSIGNED8",
            0x06 => "UNSIGNED16",
            0x07 => "UNSIGNED32",
            0x08 => "REAL32",
            0x09 => "VISIBLE_STRING",
            0x0A => "OCTET_STRING",
            0x0B => "UNICODE_STRING",
            0x0C => "TIME_OF_DAY",
            0x0D => "TIME_DIFFERENCE",
            0x0F => "DOMAIN",
            0x10 => "INTEGER24",
            0x11 => "REAL64",
            0x12 => "INTEGER40",
            0x13 => "INTEGER48",
            0x14 => "INTEGER56",
            0x15 => "INTEGER64",
            0x16 => "UNSIGNED24",
            0x18 => "UNSIGNED40",
            0x19 => "UNSIGNED48",
            0x1A => "UNSIGNED56",
            0x1B => "UNSIGNED64",
            _ => "an unknown data type",
        }
    }

    /// Whether it is an integer (signed or not) or BOOLEAN: a value nerve reads as a number.
    pub fn is_integer(self) -> bool {
        matches!(self.0, 0x01..=0x07 | 0x10 | 0x12..=0x16 | 0x18..=0x1B)
    }
}

impl fmt::Display for DataType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({:#06x})", self.name(), self.0)
    }
}

/// The `AccessType` key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    ReadOnly,
    WriteOnly,
    ReadWrite,
    /// Read-write, read in a TPDO.
    ReadWriteRead,
    /// Read-write, written by an RPDO.
    ReadWriteWrite,
    Const,
}

impl Access {
    fn parse(s: &str) -> Option<Self> {
        Some(match s.to_ascii_lowercase().as_str() {
            "ro" => Self::ReadOnly,
            "wo" => Self::WriteOnly,
            "rw" => Self::ReadWrite,
            "rwr" => Self::ReadWriteRead,
            "rww" => Self::ReadWriteWrite,
            "const" => Self::Const,
            _ => return None,
        })
    }

    pub fn code(self) -> &'static str {
        match self {
            Self::ReadOnly => "ro",
            Self::WriteOnly => "wo",
            Self::ReadWrite => "rw",
            Self::ReadWriteRead => "rwr",
            Self::ReadWriteWrite => "rww",
            Self::Const => "const",
        }
    }

    pub fn readable(self) -> bool {
        self != Self::WriteOnly
    }

    pub fn writable(self) -> bool {
        !matches!(self, Self::ReadOnly | Self::Const)
    }
}

/// The `ObjectType` key (absent: VAR).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    Domain,
    Var,
    Array,
    Record,
}

impl ObjectKind {
    fn from_code(code: i64) -> Option<Self> {
        Some(match code {
            0x2 => Self::Domain,
            0x7 => Self::Var,
            0x8 => Self::Array,
            0x9 => Self::Record,
            _ => return None,
        })
    }

    pub fn code(self) -> u8 {
        match self {
            Self::Domain => 0x2,
            Self::Var => 0x7,
            Self::Array => 0x8,
            Self::Record => 0x9,
        }
    }
}

/// One value the file describes: a VAR object, or one sub-index of an ARRAY or RECORD.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub address: Address,
    pub name: String,
    pub data_type: DataType,
    pub access: Access,
    pub pdo_mappable: bool,
    /// `DefaultValue` and a DCF's `ParameterValue`, as written.
    pub default: Option<String>,
    pub parameter_value: Option<String>,
    /// The line of its section, for messages.
    pub line: usize,
}

impl Variable {
    /// The value the device holds after configuration: `ParameterValue`, else `DefaultValue`,
    /// as an integer, `$NODEID` replaced by `node`. `None` without either; an error for a
    /// value that is not an integer.
    pub fn integer(&self, node: Option<u8>) -> Result<Option<i64>, String> {
        let Some(raw) = self.parameter_value.as_ref().or(self.default.as_ref()) else {
            return Ok(None);
        };
        parse_value(raw, node).map(Some).map_err(|e| {
            format!(
                "{} {} (line {}): value {raw:?}: {e}",
                self.address, self.name, self.line
            )
        })
    }
}

/// One object: a VAR (its value at sub-index 0), or an ARRAY or RECORD of sub-indices.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    pub index: u16,
    pub name: String,
    pub kind: ObjectKind,
    pub subs: BTreeMap<u8, Variable>,
    pub line: usize,
}

/// `[DeviceInfo]`: who made the device and what it supports.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DeviceInfo {
    pub vendor_name: Option<String>,
    pub vendor_number: Option<u32>,
    pub product_name: Option<String>,
    pub product_number: Option<u32>,
    pub revision_number: Option<u32>,
    pub nr_of_rx_pdo: Option<u16>,
    pub nr_of_tx_pdo: Option<u16>,
    /// The bitrates (kbit/s) the file's `BaudRate_*` keys say the device supports; empty
    /// when it lists none.
    pub baud_rates_kbit: Vec<u32>,
}

/// A parsed EDS or DCF.
#[derive(Debug, Clone, PartialEq)]
pub struct Eds {
    pub device: DeviceInfo,
    /// `[DeviceComissioning] NodeID` (a DCF's).
    pub node_id: Option<u8>,
    pub objects: BTreeMap<u16, Object>,
}

/// Why a file could not be read: the line (0: the whole file) and what is wrong there.
#[derive(Debug, Clone, PartialEq)]
pub struct EdsError {
    pub line: usize,
    pub message: String,
}

impl fmt::Display for EdsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.message)
        } else {
            write!(f, "line {}: {}", self.line, self.message)
        }
    }
}

impl std::error::Error for EdsError {}

fn error(line: usize, message: impl Into<String>) -> EdsError {
    EdsError {
        line,
        message: message.into(),
    }
}

/// One `[section]` with its `key=value` lines (keys lower-cased).
struct Section {
    name: String,
    line: usize,
    keys: BTreeMap<String, (String, usize)>,
}

impl Section {
    fn get(&self, key: &str) -> Option<&str> {
        self.keys
            .get(&key.to_ascii_lowercase())
            .map(|(v, _)| v.as_str())
    }

    fn line_of(&self, key: &str) -> usize {
        self.keys
            .get(&key.to_ascii_lowercase())
            .map_or(self.line, |(_, l)| *l)
    }

    fn require(&self, key: &str) -> Result<&str, EdsError> {
        self.get(key)
            .ok_or_else(|| error(self.line, format!("[{}] has no {key}", self.name)))
    }

    fn number(&self, key: &str) -> Result<Option<i64>, EdsError> {
        self.get(key)
            .map(|v| {
                parse_value(v, None).map_err(|e| {
                    error(self.line_of(key), format!("[{}] {key}={v}: {e}", self.name))
                })
            })
            .transpose()
    }
}

/// The INI layer: sections in file order; comments (`;` at the start of a line, or after
/// white space) and blank lines skipped; a duplicate section or key is an error.
fn sections(text: &str) -> Result<Vec<Section>, EdsError> {
    let mut out: Vec<Section> = Vec::new();
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let mut s = raw.trim();
        if s.is_empty() || s.starts_with(';') || s.starts_with('#') {
            continue;
        }
        if let Some(at) = s.find(" ;").or_else(|| s.find("\t;")) {
            s = s[..at].trim_end();
        }
        if let Some(rest) = s.strip_prefix('[') {
            let name = rest
                .strip_suffix(']')
                .ok_or_else(|| error(line, format!("{s:?}: a section name must end with ]")))?
                .trim()
                .to_owned();
            let key = name.to_ascii_lowercase();
            if let Some(first) = seen.insert(key, line) {
                return Err(error(
                    line,
                    format!("[{name}] again (first on line {first})"),
                ));
            }
            out.push(Section {
                name,
                line,
                keys: BTreeMap::new(),
            });
            continue;
        }
        let Some(section) = out.last_mut() else {
            return Err(error(line, format!("{s:?} before the first [section]")));
        };
        let Some((key, value)) = s.split_once('=') else {
            return Err(error(
                line,
                format!("[{}]: {s:?} is not key=value", section.name),
            ));
        };
        let key = key.trim().to_ascii_lowercase();
        if key.is_empty() {
            return Err(error(line, format!("[{}]: a key is empty", section.name)));
        }
        if let Some((_, first)) = section.keys.get(&key) {
            return Err(error(
                line,
                format!(
                    "[{}] {} again (first on line {first})",
                    section.name,
                    key.as_str()
                ),
            ));
        }
        section.keys.insert(key, (value.trim().to_owned(), line));
    }
    Ok(out)
}

/// A CiA 306 number: decimal, `0x` hexadecimal or leading-`0` octal, optionally negative,
/// optionally with `$NODEID` added (`$NODEID+0x180`, `0x180+$NODEID`).
fn parse_value(raw: &str, node: Option<u8>) -> Result<i64, String> {
    let compact: String = raw.chars().filter(|c| !c.is_whitespace()).collect();
    let upper = compact.to_ascii_uppercase();
    if upper.contains("$NODEID") {
        let rest = upper.replacen("$NODEID", "", 1);
        let rest = rest.trim_matches('+');
        let node = node.ok_or("uses $NODEID, and no node id is known")?;
        let base = if rest.is_empty() {
            0
        } else {
            parse_integer(rest)?
        };
        return Ok(base + i64::from(node));
    }
    parse_integer(&compact)
}

fn parse_integer(s: &str) -> Result<i64, String> {
    let (negative, digits) = match s.strip_prefix('-') {
        Some(d) => (true, d),
        None => (false, s.strip_prefix('+').unwrap_or(s)),
    };
    let parsed = if let Some(hex) = digits
        .strip_prefix("0x")
        .or_else(|| digits.strip_prefix("0X"))
    {
        i64::from_str_radix(hex, 16)
    } else if digits.len() > 1 && digits.starts_with('0') {
        i64::from_str_radix(&digits[1..], 8)
    } else {
        digits.parse::<i64>()
    };
    let v = parsed.map_err(|_| format!("{s:?} is not a number"))?;
    Ok(if negative { -v } else { v })
}

/// `1018sub1` -> (0x1018, 1); `1018` -> (0x1018, None); else `None`.
fn object_section(name: &str) -> Option<(u16, Option<u8>)> {
    let hex4 = |s: &str| {
        (s.len() == 4 && s.chars().all(|c| c.is_ascii_hexdigit()))
            .then(|| u16::from_str_radix(s, 16).ok())
            .flatten()
    };
    if let Some(index) = hex4(name) {
        return Some((index, None));
    }
    let lower = name.to_ascii_lowercase();
    let (index, sub) = lower.split_once("sub")?;
    let index = hex4(index)?;
    if sub.is_empty() || sub.len() > 2 || !sub.chars().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    Some((index, Some(u8::from_str_radix(sub, 16).ok()?)))
}

fn variable(s: &Section, address: Address) -> Result<Variable, EdsError> {
    let data_type = s
        .number("DataType")?
        .ok_or_else(|| error(s.line, format!("[{}] has no DataType", s.name)))?;
    let data_type = u16::try_from(data_type)
        .map(DataType)
        .map_err(|_| error(s.line_of("DataType"), format!("[{}] DataType", s.name)))?;
    let access = s.require("AccessType")?;
    let access = Access::parse(access).ok_or_else(|| {
        error(
            s.line_of("AccessType"),
            format!(
                "[{}] AccessType={access}: not ro, wo, rw, rwr, rww or const",
                s.name
            ),
        )
    })?;
    let pdo_mappable = match s.number("PDOMapping")? {
        None | Some(0) => false,
        Some(1) => true,
        Some(v) => {
            return Err(error(
                s.line_of("PDOMapping"),
                format!("[{}] PDOMapping={v}: 0 or 1", s.name),
            ));
        }
    };
    Ok(Variable {
        address,
        name: s.require("ParameterName")?.to_owned(),
        data_type,
        access,
        pdo_mappable,
        default: s.get("DefaultValue").map(str::to_owned),
        parameter_value: s.get("ParameterValue").map(str::to_owned),
        line: s.line,
    })
}

impl Eds {
    /// Reads a file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses an EDS or DCF.
    pub fn parse(text: &str) -> Result<Self, EdsError> {
        let sections = sections(text)?;
        let mut device = DeviceInfo::default();
        let mut node_id = None;
        let mut objects: BTreeMap<u16, Object> = BTreeMap::new();
        let mut listed: Vec<(u16, &Section)> = Vec::new();
        let mut subs: Vec<(u16, u8, &Section)> = Vec::new();
        let mut names: Vec<(u16, &Section)> = Vec::new();
        for s in &sections {
            let lower = s.name.to_ascii_lowercase();
            match lower.as_str() {
                "deviceinfo" => device = device_info(s)?,
                "devicecomissioning" | "devicecommissioning" => {
                    if let Some(id) = s.number("NodeID")? {
                        node_id = Some(
                            u8::try_from(id)
                                .ok()
                                .filter(|n| (1..=127).contains(n))
                                .ok_or_else(|| {
                                    error(s.line_of("NodeID"), format!("NodeID={id}: 1 to 127"))
                                })?,
                        );
                    }
                }
                "mandatoryobjects" | "optionalobjects" | "manufacturerobjects" => {
                    let count = s.number("SupportedObjects")?.unwrap_or(0);
                    for n in 1..=count {
                        let index = s.number(&n.to_string())?.ok_or_else(|| {
                            error(
                                s.line,
                                format!("[{}] SupportedObjects={count} but no {n}=", s.name),
                            )
                        })?;
                        let index = u16::try_from(index).map_err(|_| {
                            error(
                                s.line_of(&n.to_string()),
                                format!("{index:#x}: not an index"),
                            )
                        })?;
                        listed.push((index, s));
                    }
                }
                _ => match object_section(&s.name) {
                    Some((index, None)) => {
                        let kind = match s.number("ObjectType")? {
                            None => ObjectKind::Var,
                            Some(code) => ObjectKind::from_code(code).ok_or_else(|| {
                                error(
                                    s.line_of("ObjectType"),
                                    format!(
                                        "[{}] ObjectType={code:#x}: not 0x2, 0x7, 0x8 or 0x9",
                                        s.name
                                    ),
                                )
                            })?,
                        };
                        let mut object = Object {
                            index,
                            name: s.require("ParameterName")?.to_owned(),
                            kind,
                            subs: BTreeMap::new(),
                            line: s.line,
                        };
                        match kind {
                            ObjectKind::Var | ObjectKind::Domain => {
                                object
                                    .subs
                                    .insert(0, variable(s, Address { index, sub: 0 })?);
                            }
                            ObjectKind::Array if s.get("CompactSubObj").is_some() => {
                                compact_array(s, &mut object)?;
                            }
                            _ => {}
                        }
                        objects.insert(index, object);
                    }
                    Some((index, Some(sub))) => subs.push((index, sub, s)),
                    None if lower.len() == 8 && lower.ends_with("name") => {
                        if let Some((index, None)) = object_section(&s.name[..4]) {
                            names.push((index, s));
                        }
                    }
                    // FileInfo, Comments, DummyUsage, a tool's own: nothing nerve reads.
                    None => {}
                },
            }
        }
        for (index, sub, s) in subs {
            let object = objects.get_mut(&index).ok_or_else(|| {
                error(
                    s.line,
                    format!("[{}] without its object [{index:04X}]", s.name),
                )
            })?;
            if !matches!(object.kind, ObjectKind::Array | ObjectKind::Record) {
                return Err(error(
                    s.line,
                    format!("[{}]: [{index:04X}] is not an ARRAY or RECORD", s.name),
                ));
            }
            object
                .subs
                .insert(sub, variable(s, Address { index, sub })?);
        }
        for (index, s) in names {
            let Some(object) = objects.get_mut(&index) else {
                continue;
            };
            for (key, (name, _)) in &s.keys {
                if let (Ok(sub), Some(v)) = (key.parse::<u8>(), object.subs.get(&1).cloned())
                    && sub > 0
                {
                    let entry = object.subs.entry(sub).or_insert(v);
                    entry.name = name.clone();
                    entry.address.sub = sub;
                }
            }
        }
        for (index, s) in listed {
            if !objects.contains_key(&index) {
                return Err(error(
                    s.line,
                    format!(
                        "[{}] lists {index:#06x}, and the file has no [{index:04X}]",
                        s.name
                    ),
                ));
            }
        }
        Ok(Self {
            device,
            node_id,
            objects,
        })
    }

    /// The value at `at`, if the file describes it.
    pub fn get(&self, at: Address) -> Option<&Variable> {
        self.objects.get(&at.index)?.subs.get(&at.sub)
    }

    /// Whether the file describes `at` (an object, for sub-index 0 of an ARRAY or RECORD
    /// without sections for its sub-indices, its index).
    pub fn has(&self, at: Address) -> bool {
        self.get(at).is_some()
    }

    pub fn has_object(&self, index: u16) -> bool {
        self.objects.contains_key(&index)
    }
}

/// An ARRAY written with `CompactSubObj=N`: sub-index 0 (the count) and N entries alike.
fn compact_array(s: &Section, object: &mut Object) -> Result<(), EdsError> {
    let n = s.number("CompactSubObj")?.unwrap_or(0);
    let n = u8::try_from(n).map_err(|_| {
        error(
            s.line_of("CompactSubObj"),
            format!("[{}] CompactSubObj={n}: 0 to 254", s.name),
        )
    })?;
    let index = object.index;
    object.subs.insert(
        0,
        Variable {
            address: Address { index, sub: 0 },
            name: "Number of entries".into(),
            data_type: DataType::UNSIGNED8,
            access: Access::ReadOnly,
            pdo_mappable: false,
            default: Some(n.to_string()),
            parameter_value: None,
            line: s.line,
        },
    );
    let template = variable(s, Address { index, sub: 1 })?;
    for sub in 1..=n {
        let mut v = template.clone();
        v.address.sub = sub;
        v.name = format!("{}{sub}", template.name);
        object.subs.insert(sub, v);
    }
    Ok(())
}

fn device_info(s: &Section) -> Result<DeviceInfo, EdsError> {
    let u32_of = |key: &str| -> Result<Option<u32>, EdsError> {
        s.number(key)?
            .map(|v| u32::try_from(v).map_err(|_| error(s.line_of(key), format!("{key}={v}"))))
            .transpose()
    };
    let u16_of = |key: &str| -> Result<Option<u16>, EdsError> {
        Ok(u32_of(key)?.map(|v| v.min(u32::from(u16::MAX)) as u16))
    };
    let mut baud_rates_kbit = Vec::new();
    for rate in [10, 20, 50, 125, 250, 500, 800, 1000] {
        if s.number(&format!("BaudRate_{rate}"))?.unwrap_or(0) != 0 {
            baud_rates_kbit.push(rate);
        }
    }
    Ok(DeviceInfo {
        vendor_name: s.get("VendorName").map(str::to_owned),
        vendor_number: u32_of("VendorNumber")?,
        product_name: s.get("ProductName").map(str::to_owned),
        product_number: u32_of("ProductNumber")?,
        revision_number: u32_of("RevisionNumber")?,
        nr_of_rx_pdo: u16_of("NrOfRXPDO")?,
        nr_of_tx_pdo: u16_of("NrOfTXPDO")?,
        baud_rates_kbit,
    })
}

/// How the master uses an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Use {
    /// Read by SDO.
    Read,
    /// Written by SDO.
    Write,
    /// Read in a TPDO.
    Transmit,
    /// Written by an RPDO.
    Receive,
}

/// What the master needs at `at`: its data type and how it uses it.
struct Need {
    at: Address,
    what: &'static str,
    data_type: DataType,
    uses: &'static [Use],
}

const fn need(at: Address, what: &'static str, data_type: DataType, uses: &'static [Use]) -> Need {
    Need {
        at,
        what,
        data_type,
        uses,
    }
}

const fn sub(index: u16, sub: u8) -> Address {
    Address { index, sub }
}

/// The objects every drive must have for nerve's master.
const REQUIRED: [Need; 11] = [
    need(
        DEVICE_TYPE,
        "device type",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        ABORT_CONNECTION_OPTION,
        "abort connection option code (its reaction to losing the master)",
        DataType::INTEGER16,
        &[Use::Write],
    ),
    need(
        CONTROLWORD,
        "controlword",
        DataType::UNSIGNED16,
        &[Use::Receive],
    ),
    need(
        STATUSWORD,
        "statusword",
        DataType::UNSIGNED16,
        &[Use::Transmit],
    ),
    need(
        MODES_OF_OPERATION,
        "modes of operation",
        DataType::INTEGER8,
        &[Use::Write],
    ),
    need(
        MODES_OF_OPERATION_DISPLAY,
        "modes of operation display",
        DataType::INTEGER8,
        &[Use::Read],
    ),
    need(
        POSITION_ACTUAL,
        "position actual value",
        DataType::INTEGER32,
        &[Use::Transmit],
    ),
    need(
        VELOCITY_ACTUAL,
        "velocity actual value",
        DataType::INTEGER32,
        &[Use::Transmit],
    ),
    need(
        TARGET_TORQUE,
        "target torque",
        DataType::INTEGER16,
        &[Use::Receive],
    ),
    need(
        MOTOR_RATED_TORQUE,
        "motor rated torque",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        TORQUE_ACTUAL,
        "torque actual value",
        DataType::INTEGER16,
        &[Use::Transmit],
    ),
];

/// Objects the master uses when the drive has them.
const OPTIONAL: [Need; 20] = [
    need(POLARITY, "polarity", DataType::UNSIGNED8, &[Use::Read]),
    need(
        Address {
            index: ENCODER_RESOLUTION,
            sub: 1,
        },
        "position encoder resolution: encoder increments",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        Address {
            index: ENCODER_RESOLUTION,
            sub: 2,
        },
        "position encoder resolution: motor revolutions",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        Address {
            index: GEAR_RATIO,
            sub: 1,
        },
        "gear ratio: motor revolutions",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        Address {
            index: GEAR_RATIO,
            sub: 2,
        },
        "gear ratio: shaft revolutions",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        Address {
            index: FEED_CONSTANT,
            sub: 1,
        },
        "feed constant: feed",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        Address {
            index: FEED_CONSTANT,
            sub: 2,
        },
        "feed constant: shaft revolutions",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        SI_UNIT_POSITION,
        "SI unit position",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        SI_UNIT_VELOCITY,
        "SI unit velocity",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
    need(
        SYNC_COUNTER_OVERFLOW,
        "synchronous counter overflow value",
        DataType::UNSIGNED8,
        &[Use::Write],
    ),
    need(
        Address {
            index: INTERPOLATION_PERIOD,
            sub: 1,
        },
        "interpolation time period: value",
        DataType::UNSIGNED8,
        &[Use::Write],
    ),
    need(
        Address {
            index: INTERPOLATION_PERIOD,
            sub: 2,
        },
        "interpolation time period: index",
        DataType::INTEGER8,
        &[Use::Write],
    ),
    need(MAX_TORQUE, "max torque", DataType::UNSIGNED16, &[Use::Read]),
    need(
        CYCLE_PERIOD,
        "communication cycle period",
        DataType::UNSIGNED32,
        &[Use::Write],
    ),
    need(
        SYNC_WINDOW,
        "synchronous window length",
        DataType::UNSIGNED32,
        &[Use::Write],
    ),
    need(
        PRODUCER_HEARTBEAT,
        "producer heartbeat time",
        DataType::UNSIGNED16,
        &[Use::Write],
    ),
    need(ERROR_CODE, "error code", DataType::UNSIGNED16, &[Use::Read]),
    need(
        QUICK_STOP_OPTION,
        "quick stop option code",
        DataType::INTEGER16,
        &[Use::Read],
    ),
    need(
        FAULT_REACTION_OPTION,
        "fault reaction option code",
        DataType::INTEGER16,
        &[Use::Read],
    ),
    need(
        QUICK_STOP_DECELERATION,
        "quick stop deceleration",
        DataType::UNSIGNED32,
        &[Use::Read],
    ),
];

/// What the cell asks of one drive beyond the objects every drive needs.
#[derive(Debug, Clone, Copy, Default)]
pub struct DriveNeeds {
    pub node: u8,
    /// The cell writes 0x605A / 0x605E.
    pub writes_quick_stop_option: bool,
    pub writes_fault_reaction_option: bool,
    /// The cell writes 0x6085.
    pub writes_quick_stop_deceleration: bool,
    /// The bus's bitrate, bit/s.
    pub bitrate: u32,
}

/// Everything in `eds` that keeps a drive from working with nerve's master; empty when it
/// can. Each message names the object.
pub fn drive_problems(eds: &Eds, needs: &DriveNeeds) -> Vec<String> {
    let mut problems = Vec::new();
    let node = eds.node_id.or(Some(needs.node));
    if let Some(id) = eds.node_id
        && id != needs.node
    {
        problems.push(format!(
            "the DCF configures node {id} ([DeviceComissioning] NodeID), the cell node {}",
            needs.node
        ));
    }
    let kbit = needs.bitrate / 1000;
    let rates = &eds.device.baud_rates_kbit;
    if !rates.is_empty() && !rates.contains(&kbit) {
        problems.push(format!(
            "[DeviceInfo] lists {rates:?} kbit/s, not the cell's {kbit} kbit/s"
        ));
    }
    let check = |n: &Need, uses: &[Use], problems: &mut Vec<String>| {
        let Some(v) = eds.get(n.at) else {
            problems.push(format!("{} {}: absent", n.at, n.what));
            return;
        };
        if v.data_type != n.data_type {
            problems.push(format!(
                "{} {}: {}, the master needs {}",
                n.at, n.what, v.data_type, n.data_type
            ));
        }
        for u in uses {
            let fails = match u {
                Use::Read => !v.access.readable(),
                Use::Write => !v.access.writable(),
                Use::Transmit => !v.access.readable() || !v.pdo_mappable,
                Use::Receive => !v.access.writable() || !v.pdo_mappable,
            };
            if fails {
                let how = match u {
                    Use::Read => "read by SDO",
                    Use::Write => "written by SDO",
                    Use::Transmit => "mapped into a TPDO",
                    Use::Receive => "mapped into an RPDO",
                };
                problems.push(format!(
                    "{} {}: AccessType={}, PDOMapping={}; the master needs it {how}",
                    n.at,
                    n.what,
                    v.access.code(),
                    u8::from(v.pdo_mappable)
                ));
            }
        }
    };
    for n in &REQUIRED {
        check(n, n.uses, &mut problems);
    }
    // The drive watches the master: by its heartbeat consumer, else by node guarding.
    let consumer = need(
        CONSUMER_HEARTBEAT,
        "consumer heartbeat time (the drive watches the master)",
        DataType::UNSIGNED32,
        &[Use::Write],
    );
    let guarding = [
        need(
            GUARD_TIME,
            "guard time",
            DataType::UNSIGNED16,
            &[Use::Write],
        ),
        need(
            LIFE_TIME_FACTOR,
            "life time factor",
            DataType::UNSIGNED8,
            &[Use::Write],
        ),
    ];
    if eds.has(CONSUMER_HEARTBEAT) {
        check(&consumer, consumer.uses, &mut problems);
    } else if guarding.iter().all(|n| eds.has(n.at)) {
        for n in &guarding {
            check(n, n.uses, &mut problems);
        }
    } else {
        problems.push(format!(
            "{} {}: absent, and no node guarding ({GUARD_TIME}, {LIFE_TIME_FACTOR}) either: \
             the drive could not tell the master is gone",
            consumer.at, consumer.what
        ));
    }
    for n in &OPTIONAL {
        let written = (n.at == QUICK_STOP_OPTION && needs.writes_quick_stop_option)
            || (n.at == FAULT_REACTION_OPTION && needs.writes_fault_reaction_option)
            || (n.at == QUICK_STOP_DECELERATION && needs.writes_quick_stop_deceleration);
        if written {
            check(n, &[Use::Write], &mut problems);
        } else if eds.has(n.at) {
            check(n, n.uses, &mut problems);
        }
    }
    for (communication, mapping, entries, what) in [
        (
            RPDO_COMMUNICATION,
            RPDO_MAPPING,
            &RPDO1_MAPPING[..],
            "RPDO1",
        ),
        (
            TPDO_COMMUNICATION,
            TPDO_MAPPING,
            &TPDO1_MAPPING[..],
            "TPDO1",
        ),
        (
            TPDO_COMMUNICATION + 1,
            TPDO_MAPPING + 1,
            &TPDO2_MAPPING[..],
            "TPDO2",
        ),
    ] {
        pdo_problems(
            eds,
            node,
            communication,
            mapping,
            entries,
            what,
            &mut problems,
        );
    }
    problems
}

/// A PDO the cell uses: its communication record (COB-ID and transmission type, written) and
/// its mapping, written, or read-only and then holding what the cell needs.
fn pdo_problems(
    eds: &Eds,
    node: Option<u8>,
    communication: u16,
    mapping: u16,
    entries: &[u32],
    what: &str,
    problems: &mut Vec<String>,
) {
    for (at, name, data_type) in [
        (sub(communication, 1), "COB-ID", DataType::UNSIGNED32),
        (
            sub(communication, 2),
            "transmission type",
            DataType::UNSIGNED8,
        ),
    ] {
        match eds.get(at) {
            None => problems.push(format!("{at} {what} {name}: absent")),
            Some(v) if v.data_type != data_type => problems.push(format!(
                "{at} {what} {name}: {}, the master needs {data_type}",
                v.data_type
            )),
            Some(v) if !v.access.writable() => problems.push(format!(
                "{at} {what} {name}: AccessType={}; the master writes it",
                v.access.code()
            )),
            Some(_) => {}
        }
    }
    let Some(count) = eds.get(sub(mapping, 0)) else {
        problems.push(format!("{} {what} mapping: absent", sub(mapping, 0)));
        return;
    };
    if count.access.writable() {
        let missing: Vec<String> = (1..=entries.len() as u8)
            .filter(|s| !eds.has(sub(mapping, *s)))
            .map(|s| sub(mapping, s).to_string())
            .collect();
        if !missing.is_empty() {
            problems.push(format!(
                "{what} mapping {mapping:#06x}: the cell maps {} objects; absent: {}",
                entries.len(),
                missing.join(", ")
            ));
        }
        return;
    }
    // A static mapping: what the file says it holds (its count, then that many entries).
    let value = |s: u8| match eds.get(sub(mapping, s)) {
        None => Err(format!("{} absent", sub(mapping, s))),
        Some(v) => v
            .integer(node)?
            .ok_or_else(|| format!("{} has no DefaultValue", sub(mapping, s))),
    };
    let values: Result<Vec<i64>, String> = value(0).and_then(|count| {
        let count = count.clamp(0, 8) as u8;
        std::iter::once(Ok(i64::from(count)))
            .chain((1..=count).map(value))
            .collect()
    });
    let describe = |list: &[u32]| -> String {
        list.iter()
            .map(|e| {
                let (at, bits) = mapped(*e);
                format!("{:#06x}:{:02x} ({bits} bits)", at.index, at.sub)
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    match values {
        Err(e) => problems.push(format!(
            "{what} mapping {mapping:#06x} is read-only ({}) and {e}",
            count.access.code()
        )),
        Ok(v) => {
            let held: Vec<u32> = v[1..].iter().map(|e| *e as u32).collect();
            // The objects the cell needs in any order; a TPDO may carry more beside them,
            // an RPDO (every object of which the master writes) nothing else.
            let only = mapping == RPDO_MAPPING;
            let carries =
                PdoLayout::find(entries, &held).is_some() && (!only || held.len() == entries.len());
            if !carries {
                problems.push(format!(
                    "{what} mapping {mapping:#06x} is read-only ({}) and maps [{}]; the cell needs [{}], in any order{}",
                    count.access.code(),
                    describe(&held),
                    describe(entries),
                    if only { " and nothing else" } else { "" }
                ));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_decimal_hex_octal_and_node_relative() {
        assert_eq!(parse_value("10", None), Ok(10));
        assert_eq!(parse_value("0x1A", None), Ok(26));
        assert_eq!(parse_value("010", None), Ok(8));
        assert_eq!(parse_value("-5", None), Ok(-5));
        assert_eq!(parse_value("$NODEID+0x180", Some(3)), Ok(0x183));
        assert_eq!(parse_value("0x200 + $NODEID", Some(3)), Ok(0x203));
        assert!(
            parse_value("$NODEID+0x180", None)
                .unwrap_err()
                .contains("$NODEID")
        );
        assert!(
            parse_value("0xZZ", None)
                .unwrap_err()
                .contains("not a number")
        );
    }

    #[test]
    fn section_names_are_objects_and_sub_indices() {
        assert_eq!(object_section("1018"), Some((0x1018, None)));
        assert_eq!(object_section("1018sub1"), Some((0x1018, Some(1))));
        assert_eq!(object_section("1A00SUBa"), Some((0x1A00, Some(10))));
        assert_eq!(object_section("DeviceInfo"), None);
        assert_eq!(object_section("1018sub"), None);
        assert_eq!(object_section("1018Name"), None);
    }

    #[test]
    fn what_cannot_be_read_is_named_with_its_line() {
        let e =
            Eds::parse("[1000]\nParameterName=x\nDataType=0x0007\nAccessType=rx\n").unwrap_err();
        assert_eq!(e.line, 4);
        assert!(e.message.contains("AccessType=rx"), "{e}");
        let e = Eds::parse("[1000]\nDataType=0x7\n[1000]\n").unwrap_err();
        assert_eq!(e.line, 3);
        assert!(e.message.contains("first on line 1"), "{e}");
        let e = Eds::parse("x=1\n").unwrap_err();
        assert!(e.message.contains("before the first [section]"), "{e}");
        let e = Eds::parse("[1018sub1]\nParameterName=v\nDataType=7\nAccessType=ro\n").unwrap_err();
        assert!(e.message.contains("without its object"), "{e}");
        let e = Eds::parse("[OptionalObjects]\nSupportedObjects=1\n1=0x1018\n").unwrap_err();
        assert!(e.message.contains("no [1018]"), "{e}");
    }
}
