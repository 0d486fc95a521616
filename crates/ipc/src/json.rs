//! A sample as a JSON object and back, through its field list ([`Fields::visit`]): what the
//! recording writes and what rebuilding a run's time series reads. Off the real-time path.

use serde_json::{Map, Number, Value};

use crate::wire::{Codes, FieldVisitor, Fields};

/// The sample as a JSON object, one key per field; codes by name, non-finite floats as null.
pub fn to_json<T: Fields>(sample: &T) -> Value {
    let mut writer = Writer(Map::new());
    let mut copy = *sample;
    copy.visit(&mut writer);
    Value::Object(writer.0)
}

/// A sample back from [`to_json`]'s object; names the first field that is missing or wrong.
pub fn from_json<T: Fields>(value: &Value) -> Result<T, FieldError> {
    let mut sample = T::default();
    let mut reader = Reader {
        object: value.as_object(),
        error: None,
    };
    if reader.object.is_none() {
        return Err(FieldError {
            field: "(sample)",
            problem: "not a JSON object".into(),
        });
    }
    sample.visit(&mut reader);
    match reader.error {
        None => Ok(sample),
        Some(e) => Err(e),
    }
}

/// A field of a recorded sample that could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    pub field: &'static str,
    pub problem: String,
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "field `{}`: {}", self.field, self.problem)
    }
}

impl std::error::Error for FieldError {}

struct Writer(Map<String, Value>);

fn float(v: f64) -> Value {
    Number::from_f64(v).map_or(Value::Null, Value::Number)
}

impl FieldVisitor for Writer {
    fn u64(&mut self, name: &'static str, v: &mut u64) {
        self.0.insert(name.into(), Value::from(*v));
    }
    fn u32(&mut self, name: &'static str, v: &mut u32) {
        self.0.insert(name.into(), Value::from(*v));
    }
    fn f64(&mut self, name: &'static str, v: &mut f64) {
        self.0.insert(name.into(), float(*v));
    }
    fn f64s(&mut self, name: &'static str, v: &mut [f64]) {
        self.0.insert(
            name.into(),
            Value::Array(v.iter().map(|x| float(*x)).collect()),
        );
    }
    fn code(&mut self, name: &'static str, v: &mut u32, codes: Codes) {
        let value = match codes.name(*v) {
            Some(known) => Value::from(known),
            // An unknown code is recorded as its number, never hidden behind a name.
            None => Value::from(*v),
        };
        self.0.insert(name.into(), value);
    }
}

struct Reader<'a> {
    object: Option<&'a Map<String, Value>>,
    error: Option<FieldError>,
}

impl Reader<'_> {
    fn get(&mut self, name: &'static str) -> Option<&Value> {
        if self.error.is_some() {
            return None;
        }
        let found = self.object.and_then(|o| o.get(name));
        if found.is_none() {
            self.fail(name, "missing".into());
        }
        found
    }

    fn fail(&mut self, field: &'static str, problem: String) {
        self.error.get_or_insert(FieldError { field, problem });
    }

    fn uint(&mut self, name: &'static str, max: u64) -> Option<u64> {
        let value = self.get(name)?.clone();
        match value.as_u64().filter(|v| *v <= max) {
            Some(v) => Some(v),
            None => {
                self.fail(
                    name,
                    format!("expected an integer up to {max}, got {value}"),
                );
                None
            }
        }
    }
}

fn float_of(v: &Value) -> Option<f64> {
    match v {
        Value::Null => Some(f64::NAN),
        v => v.as_f64(),
    }
}

impl FieldVisitor for Reader<'_> {
    fn u64(&mut self, name: &'static str, v: &mut u64) {
        if let Some(x) = self.uint(name, u64::MAX) {
            *v = x;
        }
    }
    fn u32(&mut self, name: &'static str, v: &mut u32) {
        if let Some(x) = self.uint(name, u32::MAX as u64) {
            *v = x as u32;
        }
    }
    fn f64(&mut self, name: &'static str, v: &mut f64) {
        let Some(value) = self.get(name).cloned() else {
            return;
        };
        match float_of(&value) {
            Some(x) => *v = x,
            None => self.fail(name, format!("expected a number, got {value}")),
        }
    }
    fn f64s(&mut self, name: &'static str, v: &mut [f64]) {
        let Some(value) = self.get(name).cloned() else {
            return;
        };
        let items = value.as_array().map(Vec::as_slice).unwrap_or_default();
        if !value.is_array() || items.len() != v.len() {
            self.fail(
                name,
                format!("expected an array of {} numbers, got {value}", v.len()),
            );
            return;
        }
        for (slot, item) in v.iter_mut().zip(items) {
            match float_of(item) {
                Some(x) => *slot = x,
                None => return self.fail(name, format!("expected numbers, got {item}")),
            }
        }
    }
    fn code(&mut self, name: &'static str, v: &mut u32, codes: Codes) {
        let Some(value) = self.get(name).cloned() else {
            return;
        };
        let code = match &value {
            Value::String(s) => codes.code(s),
            other => other.as_u64().and_then(|c| u32::try_from(c).ok()),
        };
        match code {
            Some(c) => *v = c,
            None => self.fail(name, format!("unknown {codes:?} {value}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{StateSample, TelemetrySample, TorqueSample, VerdictSample};

    fn round_trip<T: Fields + PartialEq + std::fmt::Debug>(sample: T) {
        let json = to_json(&sample);
        assert_eq!(from_json::<T>(&json).unwrap(), sample, "{json}");
    }

    #[test]
    fn every_sample_round_trips_through_its_field_list() {
        let mut state = StateSample {
            seq: 41,
            index: 40,
            joints: 2,
            stop_reason: 4,
            health: 1,
            fault_kind: 3,
            fault_joint: 1,
            fault_code: 0x2310,
            ..Default::default()
        };
        state.q[..2].copy_from_slice(&[0.5, -1.0]);
        state.tau_applied[..2].copy_from_slice(&[10.0, 20.0]);
        round_trip(state);
        let mut torque = TorqueSample {
            seq: 9,
            joints: 3,
            ..Default::default()
        };
        torque.tau[..3].copy_from_slice(&[1.0, 2.0, 3.0]);
        round_trip(torque);
        let mut tm = TelemetrySample {
            dim: 2,
            ..Default::default()
        };
        tm.m_hat[..4].copy_from_slice(&[1.0, 0.1, 0.1, 2.0]);
        tm.weight_norms = [1.0, 2.0, 3.0];
        round_trip(tm);
        round_trip(VerdictSample {
            seq: 3,
            stop_reason: 1,
            value: 0.25,
            ..Default::default()
        });
    }

    #[test]
    fn arrays_stop_at_their_count_and_codes_are_names() {
        let json = to_json(&StateSample {
            joints: 2,
            stop_reason: 10,
            ..Default::default()
        });
        assert_eq!(json["q"].as_array().unwrap().len(), 2);
        assert_eq!(json["stop_reason"], "handshake_timeout");
        assert_eq!(json["health"], "ok");
        assert_eq!(json["fault_kind"], "none");
        // An unknown code stays visible as its number.
        let json = to_json(&VerdictSample {
            stop_reason: 4242,
            ..Default::default()
        });
        assert_eq!(json["stop_reason"], 4242);
    }

    #[test]
    fn a_bad_recording_names_its_field() {
        let mut json = to_json(&TorqueSample {
            joints: 2,
            ..Default::default()
        });
        json["tau"] = Value::from(vec![1.0]);
        let e = from_json::<TorqueSample>(&json).unwrap_err();
        assert_eq!(e.field, "tau");
        json.as_object_mut().unwrap().remove("seq");
        assert_eq!(from_json::<TorqueSample>(&json).unwrap_err().field, "seq");
    }
}
