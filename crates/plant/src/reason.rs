//! Every way a run can end in a safe stop.

/// Why a safe stop was latched. The numbers are what the wire carries: never reuse one.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `plant.max_missed_cycles` consecutive missing or late torques.
    DeadlineMiss = 1,
    /// The controller sent a NaN or infinite torque.
    NonFiniteTorque = 2,
    /// The newest verdict is for a tick more than `supervisor.heartbeat_timeout_ms` ago.
    SupervisorSilent = 3,
    /// The supervisor's bounds, relayed by the plant.
    TrackingError = 4,
    JointPosition = 5,
    JointVelocity = 6,
    Torque = 7,
    /// Lockstep: no torque or verdict within `plant.lockstep_timeout_s`.
    LockstepTimeout = 8,
    /// The plant adapter failed (a simulator gone unstable, a drive fault, an EMCY).
    PlantFault = 9,
    /// The first exchange: no torque or verdict within `loop.start_timeout_s`.
    HandshakeTimeout = 10,
    /// The supervisor or controller heard no state for `supervisor.plant_timeout_ms`.
    PlantSilent = 11,
    /// `plant.max_missed_cycles` consecutive incomplete measurements (a drive that does not
    /// answer SYNC).
    MeasurementMissing = 12,
    /// A peer sent a stop code this build does not know: stopped on the safe side.
    UnknownStopCode = 13,
    /// The applied torque sat at `robot.torque_limit` on some joint for
    /// `supervisor.max_saturated_s` in a row: a loop banging between its limits.
    TorqueSaturated = 14,
    /// The run ended and the arm was not at rest within `plant.end_timeout_s`.
    EndTimeout = 15,
}

impl StopReason {
    pub const ALL: [StopReason; 15] = [
        StopReason::DeadlineMiss,
        StopReason::NonFiniteTorque,
        StopReason::SupervisorSilent,
        StopReason::TrackingError,
        StopReason::JointPosition,
        StopReason::JointVelocity,
        StopReason::Torque,
        StopReason::LockstepTimeout,
        StopReason::PlantFault,
        StopReason::HandshakeTimeout,
        StopReason::PlantSilent,
        StopReason::MeasurementMissing,
        StopReason::UnknownStopCode,
        StopReason::TorqueSaturated,
        StopReason::EndTimeout,
    ];

    /// The wire code (0 means "no stop" on the wire).
    pub fn code(self) -> u32 {
        self as u32
    }

    /// The reason of a wire code; `None` for 0 and for codes this build does not know.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.code() == code)
    }

    pub fn name(self) -> &'static str {
        match self {
            StopReason::DeadlineMiss => "deadline_miss",
            StopReason::NonFiniteTorque => "non_finite_torque",
            StopReason::SupervisorSilent => "supervisor_silent",
            StopReason::TrackingError => "tracking_error",
            StopReason::JointPosition => "joint_position",
            StopReason::JointVelocity => "joint_velocity",
            StopReason::Torque => "torque",
            StopReason::LockstepTimeout => "lockstep_timeout",
            StopReason::PlantFault => "plant_fault",
            StopReason::HandshakeTimeout => "handshake_timeout",
            StopReason::PlantSilent => "plant_silent",
            StopReason::MeasurementMissing => "measurement_missing",
            StopReason::UnknownStopCode => "unknown_stop_code",
            StopReason::TorqueSaturated => "torque_saturated",
            StopReason::EndTimeout => "end_timeout",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_names_round_trip_and_unknown_codes_are_none() {
        for r in StopReason::ALL {
            assert_eq!(StopReason::from_code(r.code()), Some(r));
            assert_eq!(StopReason::from_name(r.name()), Some(r));
        }
        assert_eq!(StopReason::from_code(0), None);
        assert_eq!(StopReason::from_code(999), None);
    }
}
