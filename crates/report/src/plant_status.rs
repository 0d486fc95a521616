//! plant-status.json: what the plant process reports at the end of a run, written by the
//! plant and read back by `nerve run` (a safe stop the supervisor did not see) and by
//! `nerve bench` (overruns, skipped ticks, late torques).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::SafeStop;

/// What the plant reports at the end (plant-status.json in the run directory).
#[derive(Debug, Serialize, Deserialize)]
pub struct PlantStatus {
    pub adapter: String,
    pub cycles: u64,
    /// Torques that were missing or late at their deadline.
    pub deadline_misses: u64,
    /// Of those, the ones that arrived later (dropped, never applied).
    pub late_torques: u64,
    /// Torque samples that were not this cell's (another joint count, a future tick).
    pub rejected_torques: u64,
    /// Overruns of the plant's own clock (it woke more than a period late) and the ticks
    /// they dropped.
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub safe_stop: Option<SafeStop>,
    /// The arm at rest when the plant let go: brought to rest under control at the run's
    /// end, or the adapter's safe stop completed.
    pub at_rest: bool,
    /// The run's end: the tick it began (the duration, a signal) and the tick the arm was
    /// found at rest (null: it never was, a safe stop took over).
    pub end: Option<EndReport>,
    /// Torques `robot.torque_rate_limit` changed.
    pub slewed_torques: u64,
    pub health: HealthReport,
    /// Heap allocations on the loop thread from cycle 10 to the end of the loop (must be 0;
    /// null for a run shorter than that).
    pub cycle_allocations: Option<u64>,
    /// States iceoryx2 refused to send (a peer died mid-delivery).
    pub publish_failures: u64,
    pub final_q: Vec<f64>,
    pub final_dq: Vec<f64>,
}

/// The ticks of a run's end under control.
#[derive(Debug, Serialize, Deserialize)]
pub struct EndReport {
    pub began_seq: u64,
    pub at_rest_seq: Option<u64>,
}

/// The plant adapter's health at the end, as plant-status.json has it (with the fault, which
/// summary.json's [`crate::PlantHealth`] leaves out).
#[derive(Debug, Serialize, Deserialize)]
pub struct HealthReport {
    pub status: String,
    pub incomplete_measurements: u64,
    pub transport_errors: u64,
    pub fault: Option<String>,
    /// Frames the adapter received and did not use, by kind (drives: a TPDO of the wrong
    /// length, an SDO response nobody asked for, a frame of an unknown node, ...), and of
    /// those the frames of each joint's drive. Empty for the simulator.
    #[serde(default)]
    pub unused_frames: std::collections::BTreeMap<String, u64>,
    #[serde(default)]
    pub unused_frames_by_joint: Vec<u64>,
    /// Drives: per joint, TPDOs that came after their tick's measurement had ended (never
    /// taken) and TPDOs that came twice in a tick (the first answered an earlier SYNC).
    #[serde(default)]
    pub late_tpdos_by_joint: Vec<u64>,
    #[serde(default)]
    pub stale_tpdos_by_joint: Vec<u64>,
    /// Drives: per joint, warning EMCYs (the drive went on, its statusword showed no
    /// fault), the last one's code, and whether it still stood at the end.
    #[serde(default)]
    pub emcy_warnings_by_joint: Vec<u64>,
    #[serde(default)]
    pub last_emcy_warning_by_joint: Vec<Option<u16>>,
    #[serde(default)]
    pub emcy_warning_active_by_joint: Vec<bool>,
    /// Drives: per joint, its statusword bits beside its state over the cycles it was
    /// commanded torque in operation enabled.
    #[serde(default)]
    pub status_bits_by_joint: Vec<StatusBitsReport>,
    /// Drives: per joint, how long its drive took to answer a SYNC in the start's probe
    /// (SYNCs one at a time, so no answer passes for another's).
    #[serde(default)]
    pub sync_answer_us_by_joint: Vec<Option<SyncAnswerReport>>,
    /// Drives: per joint, its drive's device name (0x1008), where it has one.
    #[serde(default)]
    pub device_name_by_joint: Vec<Option<String>>,
    /// Drives: per joint, the brake check once the drives were disabled at the end (empty
    /// when not watched).
    #[serde(default)]
    pub brake_by_joint: Vec<BrakeReport>,
}

/// One joint's brake check at the end: how far it moved with its drive disabled.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BrakeReport {
    /// The cell says the joint has a holding brake.
    pub holding_brake: bool,
    /// rad; null when its drive did not answer during the watch.
    pub moved_rad: Option<f64>,
    /// A brake the cell names that let the joint move beyond plant.cia402.brake_slip_rad.
    pub failed: bool,
}

/// A drive's SYNC-to-TPDO times in the start's probe, us.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SyncAnswerReport {
    pub median_us: u64,
    pub worst_us: u64,
}

/// A drive's statusword bits (CiA 402 7, 9, 11, 12) over the cycles it was commanded torque.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatusBitsReport {
    pub cycles: u64,
    /// Cycles with bit 7 (warning) set.
    pub warning: u64,
    /// Cycles with bit 9 (remote) clear: not controlled over the network.
    pub not_remote: u64,
    /// Cycles with bit 11 (internal limit active) set.
    pub internal_limit: u64,
    /// Whether the drive ever set bit 12 (CST: follows the command value); one that never
    /// does is not judged by it.
    pub follows_reported: bool,
}

impl PlantStatus {
    /// The file's name in the run directory.
    pub const FILE: &str = "plant-status.json";

    /// Reads `<dir>/plant-status.json`; `None` when the plant left none (it failed before
    /// its end, or ran without `--out`) or it does not parse.
    pub fn read(dir: &Path) -> Option<Self> {
        std::fs::read_to_string(dir.join(Self::FILE))
            .ok()
            .and_then(|s| serde_json::from_str(&s).ok())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_reads_back_as_written() {
        let dir = std::env::temp_dir().join(format!("nerve-plant-status-{}", std::process::id()));
        assert!(PlantStatus::read(&dir).is_none());
        let status = PlantStatus {
            adapter: "sim".into(),
            cycles: 10_000,
            deadline_misses: 3,
            late_torques: 1,
            rejected_torques: 0,
            overruns: 2,
            skipped_ticks: 5,
            safe_stop: None,
            at_rest: false,
            end: Some(EndReport {
                began_seq: 9_000,
                at_rest_seq: Some(9_400),
            }),
            slewed_torques: 7,
            health: HealthReport {
                status: "ok".into(),
                incomplete_measurements: 0,
                transport_errors: 0,
                fault: None,
                unused_frames: [("tpdo_length".to_owned(), 3)].into_iter().collect(),
                unused_frames_by_joint: vec![3, 0],
                late_tpdos_by_joint: vec![0, 4],
                stale_tpdos_by_joint: vec![0, 1],
                emcy_warnings_by_joint: vec![0, 2],
                last_emcy_warning_by_joint: vec![None, Some(0x4310)],
                emcy_warning_active_by_joint: vec![false, true],
                status_bits_by_joint: vec![
                    StatusBitsReport::default(),
                    StatusBitsReport {
                        cycles: 100,
                        warning: 3,
                        not_remote: 0,
                        internal_limit: 7,
                        follows_reported: true,
                    },
                ],
                sync_answer_us_by_joint: vec![
                    Some(SyncAnswerReport {
                        median_us: 48,
                        worst_us: 130,
                    }),
                    None,
                ],
                device_name_by_joint: vec![Some("nerve drive-sim".into()), None],
                brake_by_joint: vec![
                    BrakeReport {
                        holding_brake: true,
                        moved_rad: Some(1e-5),
                        failed: false,
                    },
                    BrakeReport::default(),
                ],
            },
            cycle_allocations: Some(0),
            publish_failures: 0,
            final_q: vec![0.1, 0.2],
            final_dq: vec![0.0, 0.0],
        };
        crate::write_json(&dir, PlantStatus::FILE, &status).unwrap();
        let back = PlantStatus::read(&dir).unwrap();
        assert_eq!(
            (back.cycles, back.overruns, back.skipped_ticks),
            (10_000, 2, 5)
        );
        assert_eq!(back.final_q, [0.1, 0.2]);
        assert_eq!(back.end.unwrap().at_rest_seq, Some(9_400));
        assert_eq!(
            back.health.status_bits_by_joint,
            status.health.status_bits_by_joint
        );
        assert_eq!(
            back.health.sync_answer_us_by_joint,
            status.health.sync_answer_us_by_joint
        );
        assert_eq!(back.health.brake_by_joint, status.health.brake_by_joint);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
