//! The supervisor's libraries: bound checks with grace and debounce and a latched violation
//! ([`checks`]), and loop-timing histograms with HdrHistogram interval logs ([`histograms`]).
//! The supervisor process (in the `nerve` binary) wires them to the wire samples.

pub mod checks;
pub mod histograms;
