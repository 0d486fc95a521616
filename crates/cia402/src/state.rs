//! The CiA 402 device control state machine: states read from the statusword (0x6041)
//! with CiA 402's masks, and the controlword (0x6040) commands that move between them.

use std::fmt;

/// A drive's power state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DriveState {
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
}

impl DriveState {
    /// The state a statusword shows; `None` for a pattern CiA 402 does not define.
    pub fn from_statusword(statusword: u16) -> Option<Self> {
        Some(match (statusword & 0x4F, statusword & 0x6F) {
            (0x00, _) => Self::NotReadyToSwitchOn,
            (0x40, _) => Self::SwitchOnDisabled,
            (0x0F, _) => Self::FaultReactionActive,
            (0x08, _) => Self::Fault,
            (_, 0x21) => Self::ReadyToSwitchOn,
            (_, 0x23) => Self::SwitchedOn,
            (_, 0x27) => Self::OperationEnabled,
            (_, 0x07) => Self::QuickStopActive,
            _ => return None,
        })
    }

    /// The state's bits of the statusword (bits 0-3, 5, 6); voltage enabled (bit 4) is set
    /// wherever the power stage may carry voltage.
    pub fn statusword_bits(self) -> u16 {
        match self {
            Self::NotReadyToSwitchOn => 0x00,
            Self::SwitchOnDisabled => 0x40,
            Self::ReadyToSwitchOn => 0x21 | statusword::VOLTAGE_ENABLED,
            Self::SwitchedOn => 0x23 | statusword::VOLTAGE_ENABLED,
            Self::OperationEnabled => 0x27 | statusword::VOLTAGE_ENABLED,
            Self::QuickStopActive => 0x07 | statusword::VOLTAGE_ENABLED,
            Self::FaultReactionActive => 0x0F | statusword::VOLTAGE_ENABLED,
            Self::Fault => 0x08,
        }
    }

    pub fn is_fault(self) -> bool {
        matches!(self, Self::Fault | Self::FaultReactionActive)
    }
}

impl fmt::Display for DriveState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::NotReadyToSwitchOn => "not ready to switch on",
            Self::SwitchOnDisabled => "switch on disabled",
            Self::ReadyToSwitchOn => "ready to switch on",
            Self::SwitchedOn => "switched on",
            Self::OperationEnabled => "operation enabled",
            Self::QuickStopActive => "quick stop active",
            Self::FaultReactionActive => "fault reaction active",
            Self::Fault => "fault",
        })
    }
}

/// Statusword bits besides the state.
pub mod statusword {
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    pub const WARNING: u16 = 1 << 7;
    /// The drive is controlled over the network.
    pub const REMOTE: u16 = 1 << 9;
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// The drive limits what it applies (a current, torque or speed limit of its own).
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// In the cyclic synchronous modes: the drive follows the command value.
    pub const FOLLOWS_COMMAND: u16 = 1 << 12;
}

/// Controlword values of the master's commands.
pub mod controlword {
    pub const SHUTDOWN: u16 = 0x06;
    pub const SWITCH_ON: u16 = 0x07;
    pub const ENABLE_OPERATION: u16 = 0x0F;
    pub const QUICK_STOP: u16 = 0x02;
    pub const DISABLE_VOLTAGE: u16 = 0x00;
    /// Bit 7; its rising edge resets a fault.
    pub const FAULT_RESET: u16 = 0x80;
}

/// A device control command, decoded from a controlword with CiA 402's masks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Shutdown,
    /// Switch on, which is also "disable operation" from operation enabled.
    SwitchOn,
    EnableOperation,
    QuickStop,
    DisableVoltage,
    /// Bit 7 set: a fault reset on its rising edge, otherwise nothing.
    FaultReset,
}

impl Command {
    /// Every controlword is one of the commands (bits 7, 3, 2, 1, 0 decide).
    pub fn from_controlword(cw: u16) -> Self {
        if cw & 0x80 != 0 {
            Self::FaultReset
        } else if cw & 0x02 == 0 {
            Self::DisableVoltage
        } else if cw & 0x04 == 0 {
            Self::QuickStop
        } else if cw & 0x01 == 0 {
            Self::Shutdown
        } else if cw & 0x08 == 0 {
            Self::SwitchOn
        } else {
            Self::EnableOperation
        }
    }
}

impl DriveState {
    /// The state after `command` (CiA 402 transitions 2-12, 16); faults and the automatic
    /// transitions are the drive's business, not a command's.
    pub fn after(self, command: Command) -> Self {
        use Command::*;
        use DriveState::*;
        match (self, command) {
            (SwitchOnDisabled, Shutdown) => ReadyToSwitchOn,
            (ReadyToSwitchOn, SwitchOn | EnableOperation) => SwitchedOn,
            (SwitchedOn, EnableOperation) => OperationEnabled,
            (SwitchedOn | OperationEnabled, Shutdown) => ReadyToSwitchOn,
            (OperationEnabled, SwitchOn) => SwitchedOn,
            (OperationEnabled, QuickStop) => QuickStopActive,
            (QuickStopActive, EnableOperation) => OperationEnabled,
            (ReadyToSwitchOn | SwitchedOn | OperationEnabled | QuickStopActive, DisableVoltage) => {
                SwitchOnDisabled
            }
            (ReadyToSwitchOn | SwitchedOn, QuickStop) => SwitchOnDisabled,
            (state, _) => state,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [DriveState; 8] = [
        DriveState::NotReadyToSwitchOn,
        DriveState::SwitchOnDisabled,
        DriveState::ReadyToSwitchOn,
        DriveState::SwitchedOn,
        DriveState::OperationEnabled,
        DriveState::QuickStopActive,
        DriveState::FaultReactionActive,
        DriveState::Fault,
    ];

    #[test]
    fn every_state_reads_back_from_its_statusword_whatever_the_other_bits() {
        for state in ALL {
            let extra = statusword::REMOTE | statusword::FOLLOWS_COMMAND | statusword::WARNING;
            assert_eq!(
                DriveState::from_statusword(state.statusword_bits()),
                Some(state)
            );
            assert_eq!(
                DriveState::from_statusword(state.statusword_bits() | extra),
                Some(state)
            );
        }
    }

    #[test]
    fn statuswords_of_can_md_are_recognised() {
        assert_eq!(
            DriveState::from_statusword(0x0250),
            Some(DriveState::SwitchOnDisabled)
        );
        assert_eq!(
            DriveState::from_statusword(0x0231),
            Some(DriveState::ReadyToSwitchOn)
        );
        assert_eq!(
            DriveState::from_statusword(0x1237),
            Some(DriveState::OperationEnabled)
        );
        assert_eq!(DriveState::from_statusword(0x0218), Some(DriveState::Fault));
        assert_eq!(DriveState::from_statusword(0x0001), None);
    }

    #[test]
    fn the_enable_sequence_walks_to_operation_enabled_and_quick_stop_leaves_it() {
        use controlword::*;
        let mut state = DriveState::SwitchOnDisabled;
        for cw in [SHUTDOWN, SWITCH_ON, ENABLE_OPERATION] {
            state = state.after(Command::from_controlword(cw));
        }
        assert_eq!(state, DriveState::OperationEnabled);
        let stopped = state.after(Command::from_controlword(QUICK_STOP));
        assert_eq!(stopped, DriveState::QuickStopActive);
        let off = stopped.after(Command::from_controlword(DISABLE_VOLTAGE));
        assert_eq!(off, DriveState::SwitchOnDisabled);
        assert_eq!(Command::from_controlword(FAULT_RESET), Command::FaultReset);
        // Bit 3 does not matter for shutdown.
        assert_eq!(Command::from_controlword(0x0E), Command::Shutdown);
        // Enable operation cannot skip switch on disabled -> ready to switch on.
        assert_eq!(
            DriveState::SwitchOnDisabled.after(Command::EnableOperation),
            DriveState::SwitchOnDisabled
        );
    }
}
