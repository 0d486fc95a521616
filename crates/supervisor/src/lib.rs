//! The supervisor's libraries: bound checks with grace and debounce and a latched violation
//! ([`checks`]); loop-timing histograms with HdrHistogram interval logs ([`histograms`]);
//! and [`supervision`], the per-sample state machine the supervisor process drives: verdicts,
//! metrics, stream counters, the stop it saw. The process loop in the `nerve` binary only
//! moves samples between the ports, this state machine and its writer thread.

pub mod checks;
pub mod histograms;
pub mod supervision;
