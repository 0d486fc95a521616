//! The run's live progress: the supervisor's recorder thread writes `progress.json` into the
//! run directory once an interval, `nerve run` reads it for its status line (and so can a
//! user or a script, `watch cat runs/*/progress.json`).

use std::path::Path;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Live {
    /// Run time, s (seq / rate of the newest state).
    pub t_s: f64,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub overruns: u64,
    /// The tracking error now and the worst so far (m or rad).
    pub error: f64,
    pub worst_error: f64,
    pub safe_stop: bool,
}

pub const FILE: &str = "progress.json";

/// Replaces `dir/progress.json` whole (written aside, then renamed), so a reader never sees
/// half a file.
pub fn write(dir: &Path, live: &Live) -> std::io::Result<()> {
    let tmp = dir.join("progress.json.tmp");
    std::fs::write(&tmp, serde_json::to_vec(live).expect("serialises"))?;
    std::fs::rename(tmp, dir.join(FILE))
}

pub fn read(dir: &Path) -> Option<Live> {
    serde_json::from_slice(&std::fs::read(dir.join(FILE)).ok()?).ok()
}
