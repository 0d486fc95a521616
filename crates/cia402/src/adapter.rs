//! The CiA 402 master behind nerve-plant's adapter contract: what `[plant] adapter =
//! "cia402"` runs in the plant process.
//!
//! Per tick: `measure` sends SYNC and collects every drive's TPDOs until its deadline (a
//! drive that does not answer is reported as missing, and the safety policy counts it like a
//! missing torque); `apply` sends each drive its RPDO with the target torque, which the drive
//! applies at the next SYNC. `safe_stop` sends quick stop to every drive (and every later
//! `apply` repeats it); `stop` disables them. An EMCY or a drive fault is a `PlantFault`
//! naming the joint and the code: the plant latches a stop, and the quick stop reaches the
//! other drives. Every frame goes through the bus recorder into `can.log`.

use std::path::Path;
use std::time::Duration;

use nerve_can::{AnyBus, CanBus, Recorder, RecordingBus};
use nerve_config::CellConfig;
use nerve_plant::{
    Diagnostics, FaultKind, Health, HealthStatus, Measurement, PlantAdapter, PlantFault, StartError,
};

use crate::brake::BrakeWatch;
use crate::cell;
use crate::codec::NmtState;
use crate::master::{CycleFault, Master, StartProgress};
use crate::sink::BusSink;

/// Queue of the bus recorder: about a second of a two-drive cell at 1 kHz (7 frames a cycle).
const RECORDER_QUEUE: usize = 8192;

pub struct Cia402Adapter {
    master: Master,
    bus: RecordingBus<AnyBus>,
    recorder: Option<Recorder>,
    /// The drives are simulated (`[drive_sim]`): they follow SYNCs, so lockstep is possible.
    simulated: bool,
    /// Lockstep: cycles are paced to the cell's period (see `measure`).
    lockstep: bool,
    rate_hz: f64,
    cycle: u64,
    period_ns: u64,
    /// When the last cycle's SYNC went out.
    last_sync_ns: u64,
    q: Vec<f64>,
    dq: Vec<f64>,
    applied: Vec<f64>,
    statuswords: Vec<u16>,
    latency_ns: u64,
    stopping: bool,
    incomplete: u64,
    fault: Option<PlantFault>,
    /// The brake check at the end: per joint whether the cell says it has a holding brake,
    /// how long to watch, the slip allowed, and the outcome once watched.
    holding_brakes: Vec<bool>,
    brake_check_ns: u64,
    brake_slip_rad: f64,
    brake_checks: Vec<nerve_plant::BrakeCheck>,
}

impl Cia402Adapter {
    /// Opens the cell's bus and starts recording it into `can_log` (when given). Fails with
    /// a message naming the interface when the bus cannot be opened (SocketCAN on a kernel
    /// without AF_CAN, say).
    pub fn from_config(cell: &CellConfig, can_log: Option<&Path>) -> Result<Self, StartError> {
        let cfg = cell::section(cell).ok_or_else(|| StartError {
            joint: None,
            message: "the cell has no [plant.cia402] section".into(),
        })?;
        let bus = AnyBus::open(&cell::bus_spec(cfg)).map_err(|e| StartError {
            joint: None,
            message: e.to_string(),
        })?;
        Self::on_bus(cell, bus, can_log)
    }

    /// As [`Cia402Adapter::from_config`], on a bus opened by the caller (a SocketCAN socket
    /// handed over, or a test's fake of one).
    pub fn on_bus(
        cell: &CellConfig,
        bus: AnyBus,
        can_log: Option<&Path>,
    ) -> Result<Self, StartError> {
        let cfg = cell::section(cell).ok_or_else(|| StartError {
            joint: None,
            message: "the cell has no [plant.cia402] section".into(),
        })?;
        let start_error = |message: String| StartError {
            joint: None,
            message,
        };
        let master = Master::new(cell::master_params(cell, cfg))
            .map_err(|e| start_error(format!("[plant.cia402]: {e}")))?;
        let (recorder, bus) = match can_log {
            Some(path) => {
                let (recorder, tap) =
                    Recorder::start(path, &cell::interface_name(cfg), RECORDER_QUEUE)
                        .map_err(|e| start_error(format!("can.log: {e}")))?;
                (Some(recorder), RecordingBus::new(bus, tap))
            }
            None => {
                // No log wanted: a tap whose queue nobody reads would fill; record into a
                // log that is thrown away instead of complicating the bus type.
                let (recorder, tap) = Recorder::start("/dev/null", "can", RECORDER_QUEUE)
                    .map_err(|e| start_error(e.to_string()))?;
                (Some(recorder), RecordingBus::new(bus, tap))
            }
        };
        let n = cell.joints();
        Ok(Self {
            master,
            bus,
            recorder,
            simulated: cell.drive_sim.enabled,
            lockstep: cell.timing.mode == nerve_config::LoopMode::Lockstep,
            rate_hz: cell.timing.rate_hz,
            cycle: 0,
            period_ns: (1e9 / cell.timing.rate_hz).round() as u64,
            last_sync_ns: 0,
            q: cell.robot.q0.clone(),
            dq: vec![0.0; n],
            applied: vec![0.0; n],
            statuswords: vec![0; n],
            latency_ns: 0,
            stopping: false,
            incomplete: 0,
            fault: None,
            holding_brakes: cell::drives_by_joint(cfg)
                .iter()
                .map(|d| d.holding_brake)
                .collect(),
            brake_check_ns: u64::from(cfg.brake_check_ms) * 1_000_000,
            brake_slip_rad: cfg.brake_slip_rad,
            brake_checks: Vec::new(),
        })
    }

    fn joint_of(&self, node: crate::NodeId) -> Option<usize> {
        self.master.nodes().position(|n| n == node)
    }

    fn drain(&mut self) {
        while let Ok(Some(r)) = self.bus.try_receive() {
            self.master.on_frame(r.timestamp_ns, &r.frame);
        }
    }

    /// One cycle after the loop (the drives being disabled, or disabled): SYNC, the
    /// answers until the period ends, the disable again. The joints whose drives answered
    /// (bit j for joint j).
    fn cycle_after_loop(&mut self) -> u64 {
        let now = nerve_can::monotonic_ns();
        let _ = self
            .master
            .begin_cycle(now, &mut BusSink::new(&mut self.bus));
        // The whole period, at the cell's rate: a drive's SYNC monitoring (0x1006) and a
        // simulated arm's clock both count on it.
        let until = now + self.period_ns;
        loop {
            let now = nerve_can::monotonic_ns();
            if now >= until {
                break;
            }
            let wait = (until - now).min(self.period_ns / 4);
            let _ = self.bus.wait_readable(Duration::from_nanos(wait));
            self.drain();
        }
        // Whatever the cycle says (a drive that faulted says so every cycle), the joints
        // whose drives answered were measured.
        let _ = self.master.end_cycle();
        let answered = (0..self.q.len())
            .filter(|&j| self.master.answered_last_cycle(j))
            .fold(0u64, |mask, j| mask | 1 << j);
        let _ = self.master.command(&[], &mut BusSink::new(&mut self.bus));
        answered
    }

    /// The brake check (see [`crate::brake`]): watches every joint for the cell's
    /// `brake_check_ms` with the drives disabled. A joint the cell says is braked that
    /// moved beyond the slip is the error; a joint without a brake that moved is said.
    fn check_brakes(&mut self) -> Result<(), PlantFault> {
        if self.brake_check_ns == 0 {
            return Ok(());
        }
        let mut watch = BrakeWatch::new(self.holding_brakes.clone(), self.brake_slip_rad);
        let until = nerve_can::monotonic_ns() + self.brake_check_ns;
        while nerve_can::monotonic_ns() < until {
            let answered = self.cycle_after_loop();
            let q = &self.master.state().position;
            for (j, &q) in q.iter().enumerate() {
                if answered >> j & 1 == 1 {
                    watch.observe(j, q);
                }
            }
        }
        self.brake_checks = watch.checks();
        let watched_ms = self.brake_check_ns / 1_000_000;
        let mut failed = None;
        for (j, c) in self.brake_checks.iter().enumerate() {
            let moved = c
                .moved_rad
                .map_or("was not measured".into(), |m| format!("moved {m:.4} rad"));
            if c.failed() {
                eprintln!(
                    "joint {}: its holding brake did not hold: {moved} in the {watched_ms} ms \
                     after its drive was disabled (plant.cia402.brake_slip_rad = {})",
                    j + 1,
                    self.brake_slip_rad
                );
                failed.get_or_insert(j);
            } else if !c.holding_brake && c.moved_beyond_slip {
                eprintln!(
                    "joint {}: has no holding brake in the cell ([[plant.cia402.drive]] \
                     holding_brake) and {moved} in the {watched_ms} ms after its drive was \
                     disabled: nothing holds it",
                    j + 1
                );
            } else if c.holding_brake && c.moved_rad.is_none() {
                eprintln!(
                    "joint {}: its brake was not checked: its drive did not answer in the \
                     {watched_ms} ms after it was disabled",
                    j + 1
                );
            }
        }
        match failed {
            Some(j) => Err(PlantFault {
                kind: FaultKind::BrakeNotHolding,
                joint: Some(j),
                code: None,
                t_s: self.cycle as f64 / self.rate_hz,
            }),
            None => Ok(()),
        }
    }

    fn fault_of(&self, f: CycleFault) -> PlantFault {
        let t_s = self.cycle as f64 / self.rate_hz;
        let (kind, joint, code) = match f {
            CycleFault::Bus(e) => (FaultKind::Bus, None, Some(e.class())),
            CycleFault::Emergency { node, code, .. } => {
                (FaultKind::Emergency, self.joint_of(node), Some(code.into()))
            }
            CycleFault::DriveFault {
                node,
                statusword,
                emcy_code,
            } => (
                FaultKind::DriveFault,
                self.joint_of(node),
                Some(emcy_code.map_or(statusword.into(), u32::from)),
            ),
            CycleFault::NodeState {
                node,
                state: NmtState::BootUp,
            } => (FaultKind::Rebooted, self.joint_of(node), None),
            CycleFault::NodeState { node, state } => (
                FaultKind::LeftOperational,
                self.joint_of(node),
                Some(u32::from(state as u8)),
            ),
            CycleFault::NotEnabled {
                node,
                statusword,
                first,
            } => (
                if first {
                    FaultKind::NotEnabled
                } else {
                    FaultKind::LeftEnabled
                },
                self.joint_of(node),
                Some(statusword.into()),
            ),
            CycleFault::Unsent { .. } => (FaultKind::CommandsUnsent, None, None),
            CycleFault::NotFollowing { node, statusword } => (
                FaultKind::NotFollowing,
                self.joint_of(node),
                Some(statusword.into()),
            ),
            CycleFault::Missing(_) => unreachable!("missing TPDOs are a measurement, not a fault"),
        };
        PlantFault {
            kind,
            joint,
            code,
            t_s,
        }
    }
}

impl PlantAdapter for Cia402Adapter {
    fn kind(&self) -> &'static str {
        nerve_config::AdapterKind::Cia402.name()
    }

    fn joints(&self) -> usize {
        self.q.len()
    }

    /// Only simulated drives follow the master's SYNCs instead of the clock.
    fn supports_lockstep(&self) -> bool {
        self.simulated
    }

    fn start(&mut self) -> Result<(), StartError> {
        loop {
            let now = nerve_can::monotonic_ns();
            let progress = self
                .master
                .poll_start(now, &mut BusSink::new(&mut self.bus))
                .map_err(|e| StartError {
                    joint: None,
                    message: e.to_string(),
                })?;
            let StartProgress::Pending { next_poll_ns } = progress else {
                for note in self.master.start_notes() {
                    eprintln!("{note}");
                }
                for (j, node) in self.master.nodes().enumerate() {
                    if let Some(name) = self.master.device_name_of(j) {
                        eprintln!("drive {node}: {name:?} (0x1008), joint {}", j + 1);
                    }
                }
                return Ok(());
            };
            let wait = next_poll_ns.saturating_sub(now).min(10_000_000);
            let _ = self.bus.wait_readable(Duration::from_nanos(wait));
            self.drain();
        }
    }

    fn measure(&mut self, deadline_ns: u64) -> Result<Measurement, PlantFault> {
        let mut now = nerve_can::monotonic_ns();
        if self.lockstep {
            // Lockstep on a bus still runs no faster than the cell's rate: a bus carries only
            // so many frames a second (python-can's udp_multicast goes through the network
            // interface, which drops what it cannot send), and a lost TPDO would stall the
            // cycle. The drives advance by SYNCs, so the run stays deterministic.
            let due = self.last_sync_ns.saturating_add(self.period_ns);
            while now < due {
                std::thread::sleep(Duration::from_nanos(due - now));
                now = nerve_can::monotonic_ns();
            }
        }
        self.last_sync_ns = now;
        // What came since the last measurement answered an earlier SYNC: the master must
        // see it before this one's, or a late TPDO would pass for this tick's.
        self.drain();
        let mut sink = BusSink::new(&mut self.bus);
        let _ = self.master.begin_cycle(now, &mut sink);
        loop {
            self.keep_alive();
            if self.master.cycle_complete() {
                break;
            }
            let now = nerve_can::monotonic_ns();
            if now >= deadline_ns {
                break;
            }
            let _ = self
                .bus
                .wait_readable(Duration::from_nanos(deadline_ns - now));
        }
        let result = self.master.end_cycle().map(|_| ());
        let state = self.master.state();
        self.q.copy_from_slice(&state.position);
        self.dq.copy_from_slice(&state.velocity);
        self.statuswords.copy_from_slice(&state.statusword);
        self.latency_ns = state.tpdo_latency_ns.unwrap_or(0);
        self.cycle += 1;
        match result {
            Ok(()) => Ok(Measurement::Complete),
            Err(CycleFault::Missing(nodes)) => {
                self.incomplete += 1;
                let joints = nodes
                    .iter()
                    .filter_map(|n| self.joint_of(n))
                    .fold(0u8, |mask, j| mask | 1 << j);
                Ok(Measurement::Missing { joints })
            }
            Err(f) => {
                let fault = self.fault_of(f);
                self.fault.get_or_insert(fault);
                Err(fault)
            }
        }
    }

    fn state(&self) -> (&[f64], &[f64]) {
        (&self.q, &self.dq)
    }

    fn apply(&mut self, tau: &[f64]) -> Result<&[f64], PlantFault> {
        let _ = self.master.command(tau, &mut BusSink::new(&mut self.bus));
        if self.stopping {
            // The drives brake by themselves: report what they measure.
            self.applied.copy_from_slice(&self.master.state().torque);
        } else {
            for (j, (a, t)) in self.applied.iter_mut().zip(tau).enumerate() {
                // What the drive will apply: the target as the per-mille RPDO carries it.
                *a = self
                    .master
                    .scaling(j)
                    .map_or(*t, |s| s.per_mille_to_torque(s.torque_to_per_mille(*t)));
            }
        }
        Ok(&self.applied)
    }

    fn safe_stop(&mut self) {
        self.stopping = true;
        self.master.quick_stop(&mut BusSink::new(&mut self.bus));
    }

    fn is_stopping(&self) -> bool {
        self.stopping
    }

    fn at_rest(&self) -> bool {
        self.master.at_rest()
    }

    /// Disable voltage to every drive. A synchronous RPDO takes effect at the next SYNC, so
    /// the master goes on cycling (SYNC, TPDOs, the disable command again) until every drive
    /// shows switch on disabled, for at most the SDO timeout (a drive that does not confirm
    /// is left to its heartbeat consumer, which quick-stops it once the master is gone).
    /// Then the brake check: a braked joint that moves fails the stop
    /// ([`FaultKind::BrakeNotHolding`]).
    fn stop(&mut self) -> Result<(), PlantFault> {
        self.master.disable(&mut BusSink::new(&mut self.bus));
        let give_up =
            nerve_can::monotonic_ns() + self.master.params().sdo_timeout.as_nanos() as u64;
        while !self.master.is_disabled() && nerve_can::monotonic_ns() < give_up {
            self.cycle_after_loop();
        }
        let brakes = self.check_brakes();
        // After the loop, so a line on stderr costs the cycle nothing: a candump log that
        // misses frames must say so.
        if let Some(recorder) = self.recorder.take() {
            match recorder.finish() {
                Ok(r) if r.dropped > 0 => eprintln!(
                    "can.log: {} of {} frames were not recorded (the recorder's queue was full)",
                    r.dropped,
                    r.written + r.dropped
                ),
                Ok(_) => {}
                Err(e) => eprintln!("can.log: {e}"),
            }
        }
        brakes
    }

    fn health(&self) -> Health {
        let c = self.bus.counters();
        let transport_errors = c.tx_queue_full + c.error_frames + c.malformed;
        Health {
            status: if self.fault.is_some() {
                HealthStatus::Faulted
            } else if self.incomplete > 0 || transport_errors > 0 {
                HealthStatus::Degraded
            } else {
                HealthStatus::Ok
            },
            incomplete_measurements: self.incomplete,
            transport_errors,
            fault: self.fault,
        }
    }

    fn diagnostics(&self) -> Diagnostics {
        let unused = self.master.unused_frames();
        Diagnostics {
            unused_frames: unused
                .by_kind()
                .into_iter()
                .filter(|(_, n)| *n > 0)
                .collect(),
            unused_frames_by_joint: (0..self.q.len())
                .map(|j| self.master.unused_frames_of(j))
                .collect(),
            late_tpdos_by_joint: (0..self.q.len())
                .map(|j| self.master.late_and_stale_tpdos_of(j).0)
                .collect(),
            stale_tpdos_by_joint: (0..self.q.len())
                .map(|j| self.master.late_and_stale_tpdos_of(j).1)
                .collect(),
            emcy_warnings_by_joint: (0..self.q.len())
                .map(|j| self.master.emcy_warnings_of(j).0)
                .collect(),
            last_emcy_warning_by_joint: (0..self.q.len())
                .map(|j| self.master.emcy_warnings_of(j).1)
                .collect(),
            emcy_warning_active_by_joint: (0..self.q.len())
                .map(|j| self.master.emcy_warnings_of(j).2)
                .collect(),
            status_bits_by_joint: (0..self.q.len())
                .map(|j| {
                    let b = self.master.status_bits_of(j);
                    nerve_plant::StatusBitCounts {
                        cycles: b.cycles,
                        warning: b.warning,
                        not_remote: b.not_remote,
                        internal_limit: b.internal_limit,
                        follows_reported: b.follows_reported,
                    }
                })
                .collect(),
            device_name_by_joint: (0..self.q.len())
                .map(|j| self.master.device_name_of(j).map(str::to_owned))
                .collect(),
            brake_by_joint: self.brake_checks.clone(),
            sync_answer_us_by_joint: (0..self.q.len())
                .map(|j| {
                    self.master
                        .sync_answer_of(j)
                        .map(|(median, worst)| (median / 1000, worst / 1000))
                })
                .collect(),
        }
    }

    fn keep_alive(&mut self) {
        // Answers in the meantime (heartbeats, a late TPDO, the last SYNC's answers) are the
        // master's to see before it sends another SYNC.
        self.drain();
        let now = nerve_can::monotonic_ns();
        self.master
            .keep_alive(now, &mut BusSink::new(&mut self.bus));
    }

    fn measure_latency_ns(&self) -> u64 {
        self.latency_ns
    }

    fn statuswords(&self) -> &[u16] {
        &self.statuswords
    }
}
