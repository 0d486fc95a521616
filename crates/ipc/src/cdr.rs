//! A sample as a ROS 2 message: its `ros2msg` schema text and its CDR bytes, both from its
//! field list ([`Fields::visit`]). This is the recording's compact encoding: Foxglove Studio
//! and the MCAP tools decode `ros2msg` + `cdr` channels without a plugin, and a state sample
//! takes about 230 bytes instead of about 700 as JSON text.
//!
//! CDR here is the plain (XCDR1) little-endian encoding ROS 2 writes: a 4-byte encapsulation
//! header `00 01 00 00`, then every field in order, each aligned to its own size counted from
//! the end of the header; an array is a `uint32` count followed by its elements. Every field
//! of a sample is an unsigned integer, a float64 or an array of float64 (`uint32` codes carry
//! the names of their enumeration in the schema's comments).

use crate::wire::{Codes, FieldVisitor, Fields};

/// The encapsulation header of little-endian plain CDR.
const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The `ros2msg` schema text of a sample: one `type name` line per field.
pub fn schema<T: Fields>() -> String {
    let mut s = Schema(String::new());
    T::default().visit(&mut s);
    s.0
}

/// Appends the CDR encoding of `sample` to `out` (cleared first). Allocation-free once `out`
/// has grown to a sample's size.
pub fn encode<T: Fields>(sample: &T, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&HEADER);
    let mut copy = *sample;
    copy.visit(&mut Encoder(out));
}

/// Decodes a sample from [`encode`]'s bytes; names the first field that does not fit.
pub fn decode<T: Fields>(bytes: &[u8]) -> Result<T, DecodeError> {
    if bytes.len() < HEADER.len() || bytes[..2] != HEADER[..2] {
        return Err(DecodeError {
            field: "(header)",
            problem: "not little-endian plain CDR".into(),
        });
    }
    let mut sample = T::default();
    let mut d = Decoder {
        data: &bytes[HEADER.len()..],
        at: 0,
        error: None,
    };
    sample.visit(&mut d);
    match d.error {
        None => Ok(sample),
        Some(e) => Err(e),
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeError {
    pub field: &'static str,
    pub problem: String,
}

impl std::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "field `{}`: {}", self.field, self.problem)
    }
}

impl std::error::Error for DecodeError {}

struct Schema(String);

impl Schema {
    fn line(&mut self, ty: &str, name: &str) {
        self.0.push_str(ty);
        self.0.push(' ');
        self.0.push_str(name);
        self.0.push('\n');
    }
}

impl FieldVisitor for Schema {
    fn u64(&mut self, name: &'static str, _: &mut u64) {
        self.line("uint64", name);
    }
    fn u32(&mut self, name: &'static str, _: &mut u32) {
        self.line("uint32", name);
    }
    fn f64(&mut self, name: &'static str, _: &mut f64) {
        self.line("float64", name);
    }
    fn f64s(&mut self, name: &'static str, _: &mut [f64]) {
        self.line("float64[]", name);
    }
    fn u32s(&mut self, name: &'static str, _: &mut [u32]) {
        self.line("uint32[]", name);
    }
    fn code(&mut self, name: &'static str, _: &mut u32, codes: Codes) {
        let names: Vec<String> = (0..64)
            .filter_map(|c| codes.name(c).map(|n| format!("{c} {n}")))
            .collect();
        self.0.push_str(&format!("# {}\n", names.join(", ")));
        self.line("uint32", name);
    }
}

struct Encoder<'a>(&'a mut Vec<u8>);

impl Encoder<'_> {
    fn align(&mut self, to: usize) {
        while !(self.0.len() - HEADER.len()).is_multiple_of(to) {
            self.0.push(0);
        }
    }
}

impl FieldVisitor for Encoder<'_> {
    fn u64(&mut self, _: &'static str, v: &mut u64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, _: &'static str, v: &mut u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, _: &'static str, v: &mut f64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, _: &'static str, v: &mut [f64]) {
        self.align(4);
        self.0.extend_from_slice(&(v.len() as u32).to_le_bytes());
        for x in v.iter() {
            self.align(8);
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn u32s(&mut self, _: &'static str, v: &mut [u32]) {
        self.align(4);
        self.0.extend_from_slice(&(v.len() as u32).to_le_bytes());
        for x in v.iter() {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn code(&mut self, name: &'static str, v: &mut u32, _: Codes) {
        self.u32(name, v);
    }
}

struct Decoder<'a> {
    data: &'a [u8],
    at: usize,
    error: Option<DecodeError>,
}

impl Decoder<'_> {
    fn take<const N: usize>(&mut self, field: &'static str) -> Option<[u8; N]> {
        if self.error.is_some() {
            return None;
        }
        let start = self.at.next_multiple_of(N.min(8));
        match self.data.get(start..start + N) {
            Some(b) => {
                self.at = start + N;
                Some(b.try_into().expect("N bytes"))
            }
            None => {
                self.error = Some(DecodeError {
                    field,
                    problem: format!("the message ends at byte {}", self.data.len()),
                });
                None
            }
        }
    }
}

impl Decoder<'_> {
    /// An array's count, which must be the one the sample's own count field gives.
    fn count(&mut self, name: &'static str, expected: usize) -> bool {
        let Some(n) = self.take::<4>(name).map(u32::from_le_bytes) else {
            return false;
        };
        if n as usize != expected {
            self.error.get_or_insert(DecodeError {
                field: name,
                problem: format!("{n} values, but the sample's count says {expected}"),
            });
            return false;
        }
        true
    }
}

impl FieldVisitor for Decoder<'_> {
    fn u64(&mut self, name: &'static str, v: &mut u64) {
        if let Some(b) = self.take::<8>(name) {
            *v = u64::from_le_bytes(b);
        }
    }
    fn u32(&mut self, name: &'static str, v: &mut u32) {
        if let Some(b) = self.take::<4>(name) {
            *v = u32::from_le_bytes(b);
        }
    }
    fn f64(&mut self, name: &'static str, v: &mut f64) {
        if let Some(b) = self.take::<8>(name) {
            *v = f64::from_le_bytes(b);
        }
    }
    fn f64s(&mut self, name: &'static str, v: &mut [f64]) {
        if !self.count(name, v.len()) {
            return;
        }
        for x in v.iter_mut() {
            match self.take::<8>(name) {
                Some(b) => *x = f64::from_le_bytes(b),
                None => return,
            }
        }
    }
    fn u32s(&mut self, name: &'static str, v: &mut [u32]) {
        if !self.count(name, v.len()) {
            return;
        }
        for x in v.iter_mut() {
            match self.take::<4>(name) {
                Some(b) => *x = u32::from_le_bytes(b),
                None => return,
            }
        }
    }
    fn code(&mut self, name: &'static str, v: &mut u32, _: Codes) {
        self.u32(name, v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{StateSample, TelemetrySample, TorqueSample, VerdictSample};

    fn round_trip<T: Fields + PartialEq + std::fmt::Debug>(sample: T) -> usize {
        let mut bytes = Vec::new();
        encode(&sample, &mut bytes);
        assert_eq!(decode::<T>(&bytes).unwrap(), sample);
        bytes.len()
    }

    #[test]
    fn every_sample_round_trips_and_is_compact() {
        let mut state = StateSample {
            seq: 7,
            index: 7,
            joints: 2,
            stop_reason: 1,
            ..Default::default()
        };
        state.q[..2].copy_from_slice(&[0.1, -0.2]);
        state.statusword[..2].copy_from_slice(&[0x1237, 0x0627]);
        let bytes = round_trip(state);
        assert!(bytes < 290, "a two-joint state takes {bytes} bytes");
        let mut t = TorqueSample {
            joints: 6,
            ..Default::default()
        };
        t.tau[5] = 3.5;
        round_trip(t);
        round_trip(TelemetrySample {
            dim: 2,
            weight_norms: [1.0, 2.0, 3.0],
            ..Default::default()
        });
        round_trip(VerdictSample {
            seq: 1,
            value: 0.25,
            ..Default::default()
        });
    }

    #[test]
    fn the_bytes_are_plain_little_endian_cdr() {
        let v = VerdictSample {
            seq: 1,
            t_ns: 2,
            stop_reason: 3,
            index: 4,
            stop_seq: 5,
            value: 0.5,
            bound: 1.0,
        };
        let mut bytes = Vec::new();
        encode(&v, &mut bytes);
        let mut expected = vec![0, 1, 0, 0];
        expected.extend(1u64.to_le_bytes());
        expected.extend(2u64.to_le_bytes());
        expected.extend(3u32.to_le_bytes());
        expected.extend(4u32.to_le_bytes());
        expected.extend(5u64.to_le_bytes());
        expected.extend(0.5f64.to_le_bytes());
        expected.extend(1.0f64.to_le_bytes());
        assert_eq!(bytes, expected);
        // An array: its count, padding to 8, then the elements.
        let t = TorqueSample {
            joints: 1,
            ..Default::default()
        };
        encode(&t, &mut bytes);
        // seq, index, t_ns, state_received_ns, compute_ns (40 bytes), joints (4), count (4):
        // the element starts at 48, already aligned.
        assert_eq!(bytes.len(), 4 + 48 + 8);
        assert_eq!(&bytes[4 + 44..4 + 48], &1u32.to_le_bytes());
    }

    #[test]
    fn the_schema_lists_every_field_with_its_type() {
        let s = schema::<StateSample>();
        assert!(s.starts_with("uint64 seq\nuint64 index\n"), "{s}");
        assert!(
            s.contains("float64[] q\n") && s.contains("uint32 joints\n"),
            "{s}"
        );
        assert!(s.contains("# 0 none, 1 deadline_miss"), "{s}");
    }

    #[test]
    fn a_truncated_or_foreign_message_names_its_field() {
        let mut bytes = Vec::new();
        encode(
            &TorqueSample {
                joints: 2,
                ..Default::default()
            },
            &mut bytes,
        );
        let e = decode::<TorqueSample>(&bytes[..bytes.len() - 4]).unwrap_err();
        assert_eq!(e.field, "tau");
        assert_eq!(
            decode::<TorqueSample>(b"{\"json\"").unwrap_err().field,
            "(header)"
        );
    }
}
