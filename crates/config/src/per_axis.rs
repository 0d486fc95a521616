//! Per-axis values written either as one number for every axis or as an array.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, Deserializer, SeqAccess, Visitor};

/// `lambda = 15.0` (every axis) or `lambda = [15.0, 10.0]` (one per axis).
#[derive(Debug, Clone, PartialEq)]
pub enum PerAxis {
    All(f64),
    Each(Vec<f64>),
}

impl PerAxis {
    /// The value for each of `n` axes. Validation has checked that an array has length `n`.
    pub fn resolve(&self, n: usize) -> Vec<f64> {
        match self {
            PerAxis::All(v) => vec![*v; n],
            PerAxis::Each(v) => v.clone(),
        }
    }

    /// The values as written (one for `All`).
    pub fn values(&self) -> &[f64] {
        match self {
            PerAxis::All(v) => std::slice::from_ref(v),
            PerAxis::Each(v) => v,
        }
    }
}

impl<'de> Deserialize<'de> for PerAxis {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct PerAxisVisitor;

        impl<'de> Visitor<'de> for PerAxisVisitor {
            type Value = PerAxis;

            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or an array of numbers")
            }

            fn visit_f64<E: de::Error>(self, v: f64) -> Result<PerAxis, E> {
                Ok(PerAxis::All(v))
            }

            fn visit_i64<E: de::Error>(self, v: i64) -> Result<PerAxis, E> {
                Ok(PerAxis::All(v as f64))
            }

            fn visit_u64<E: de::Error>(self, v: u64) -> Result<PerAxis, E> {
                Ok(PerAxis::All(v as f64))
            }

            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<PerAxis, A::Error> {
                let mut values = Vec::new();
                while let Some(v) = seq.next_element::<f64>()? {
                    values.push(v);
                }
                Ok(PerAxis::Each(values))
            }
        }

        deserializer.deserialize_any(PerAxisVisitor)
    }
}
