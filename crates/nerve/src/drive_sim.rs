//! `nerve drive-sim CELL.toml`: the cell's drives, simulated, on the cell's bus. Every drive
//! is a nerve-cia402 `SimDrive` (NMT, SDO server, PDO mapping, the CiA 402 state machine,
//! heartbeat producer and consumer, EMCY, the faults of `[drive_sim.faults]`); together
//! they move the arm with the simulator's dynamics (`[plant.sim]`: substeps, friction,
//! disturbances, payloads, brake), one period per SYNC, so the drives run in lockstep and in
//! real time alike. On each SYNC the arm first moves over the period that ends (under the
//! torques the drives latched at the SYNC before), the drives measure it, then they take the
//! SYNC, answer with their TPDOs and latch the target they received since: a torque computed
//! from s_k acts over [t_k+1, t_k+2], one period later than the simulator adapter applies it
//! (its `actuation_delay_cycles` is ignored here: the drives make that delay themselves).
//!
//! The faults' times count from the first SYNC the drives see (the master's start, within
//! milliseconds of the run's t = 0).
//!
//! When the SYNCs stop for longer than the drives' heartbeat consumer time (the master is
//! gone), time goes on by the clock: the drives' own reaction (quick stop) brakes the arm
//! to rest as it would on a real cell. On SIGINT/SIGTERM it writes drive-sim-status.json.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use nalgebra::DVector;
use nerve_can::{AnyBus, CanBus};
use nerve_cia402::codec::is_sync;
use nerve_cia402::{
    Actuation, BusSink, DelayLine, DriveStatus, JointMeasurement, NodeState, SimDrive, cell,
};
use nerve_config::LoopMode;
use nerve_rt::now_ns;
use nerve_sim::SimPlant;
use serde::Serialize;

use crate::common::{CellArgs, setup_rt, stop_flag, stopped, write_json};
use crate::log::say;

/// drive-sim-status.json.
#[derive(Debug, Serialize)]
struct DriveSimStatus {
    /// SYNCs the drives answered (periods the arm moved by them).
    syncs: u64,
    /// Periods the arm moved by the clock once the master was gone.
    periods_after_master_lost: u64,
    drives: Vec<DriveReport>,
    /// Every joint at a standstill at the end.
    at_rest: bool,
    /// Heap allocations of the drives' loop from the tenth SYNC to the end (must be 0; null
    /// for a run shorter than that).
    cycle_allocations: Option<u64>,
    final_q: Vec<f64>,
    final_dq: Vec<f64>,
    /// The noise it put on the bus (`[drive_sim.faults] noise_per_s`), by the master's
    /// count each frame lands in, and of those the frames of each joint's drive.
    noise: std::collections::BTreeMap<&'static str, u64>,
    noise_by_joint: Vec<u64>,
    /// Frames the late drive (`[drive_sim.faults] late_joint`) sent late, and the TPDOs
    /// it discarded because they would have come after its synchronous window (0x1007).
    frames_sent_late: u64,
    tpdos_discarded_by_window: u64,
}

#[derive(Debug, Serialize)]
struct DriveReport {
    joint: usize,
    node: u8,
    nmt: String,
    state: String,
    statusword: u16,
    mode_display: i8,
    /// When the drive's heartbeat consumer fired (the master was lost), s after start.
    heartbeat_consumer_fired_s: Option<f64>,
    emergency: Option<u16>,
    silent: bool,
    tpdos_dropped: u64,
    /// 0x605A and 0x605E as the master left them (CiA 402's 2 and 0 if it wrote neither).
    quick_stop_option: i16,
    fault_reaction_option: i16,
}

fn report(joint: usize, s: &DriveStatus, started_ns: u64) -> DriveReport {
    DriveReport {
        joint: joint + 1,
        node: s.node.get(),
        nmt: match s.nmt {
            NodeState::Initialising => "initialising",
            NodeState::PreOperational => "pre_operational",
            NodeState::Operational => "operational",
            NodeState::Stopped => "stopped",
        }
        .into(),
        state: s.state.to_string(),
        statusword: s.statusword,
        mode_display: s.mode_display,
        heartbeat_consumer_fired_s: s
            .heartbeat_consumer_fired_at_ns
            .map(|t| t.saturating_sub(started_ns) as f64 / 1e9),
        emergency: s.emergency,
        silent: s.silent,
        tpdos_dropped: s.tpdos_dropped,
        quick_stop_option: s.quick_stop_option,
        fault_reaction_option: s.fault_reaction_option,
    }
}

/// The arm and the drives that move it.
struct Cell {
    drives: Vec<SimDrive>,
    /// A second device answering as joint `.0`'s drive (`[drive_sim.faults]
    /// duplicate_node_joint`): it hears and answers everything, measures that joint, and
    /// moves nothing.
    twin: Option<(usize, SimDrive)>,
    plant: SimPlant,
    tau: DVector<f64>,
    brake_deceleration: f64,
}

impl Cell {
    /// One period: every drive's actuation, then every drive measures the result. Any drive
    /// braking brakes the whole arm (the simulator brakes all joints together) until it
    /// stands; then the joints whose brakes do not hold ([`Actuation::Free`]) move under
    /// gravity beside the others, held.
    fn advance(&mut self) {
        // The gentlest quick stop ramp (0x6085) of the braking drives that were given one,
        // else the simulator's own.
        let mut braking: Option<f64> = None;
        let (mut held, mut free) = (0u64, 0u64);
        for (j, d) in self.drives.iter().enumerate() {
            match d.actuation() {
                Actuation::Torque(t) => self.tau[j] = t,
                Actuation::Brake => {
                    let ramp = d
                        .quick_stop_deceleration_rad_s2()
                        .unwrap_or(self.brake_deceleration);
                    braking = Some(braking.map_or(ramp, |b| b.min(ramp)));
                    held |= 1 << j;
                }
                Actuation::Free => {
                    self.tau[j] = 0.0;
                    free |= 1 << j;
                }
            }
        }
        let held_stand = (0..self.drives.len())
            .filter(|j| held >> j & 1 == 1)
            .all(|j| self.plant.state().1[j] == 0.0);
        if free != 0 && held_stand {
            if self.plant.step_with_locked(&self.tau, held).is_err() {
                self.plant.hold();
            }
        } else if let Some(deceleration) = braking {
            self.plant.brake_step(deceleration);
        } else if self.plant.step(&self.tau).is_err() {
            // The arm went unstable: the drives hold it (their brakes) from here on.
            self.plant.hold();
        }
        let (q, dq) = self.plant.state();
        let applied = self.plant.applied();
        for (j, d) in self.drives.iter_mut().enumerate() {
            d.set_measured(JointMeasurement {
                position_rad: q[j],
                velocity_rad_s: dq[j],
                torque_nm: applied[j],
            });
        }
        if let Some((j, twin)) = &mut self.twin {
            twin.set_measured(JointMeasurement {
                position_rad: q[*j],
                velocity_rad_s: dq[*j],
                torque_nm: applied[*j],
            });
        }
    }

    fn measure_initial(&mut self) {
        let (q, dq) = self.plant.state();
        for (j, d) in self.drives.iter_mut().enumerate() {
            d.set_measured(JointMeasurement {
                position_rad: q[j],
                velocity_rad_s: dq[j],
                torque_nm: 0.0,
            });
        }
        if let Some((j, twin)) = &mut self.twin {
            twin.set_measured(JointMeasurement {
                position_rad: q[*j],
                velocity_rad_s: dq[*j],
                torque_nm: 0.0,
            });
        }
    }
}

pub fn run(args: &CellArgs, out: Option<&Path>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let cfg = cell::section(&cell).ok_or_else(|| {
        format!(
            "{}: nerve drive-sim simulates the drives of a cell with [plant] adapter = \"cia402\" and its [plant.cia402]",
            args.cell.display()
        )
    })?;
    let mut bus = AnyBus::open(&cell::bus_spec(cfg)).map_err(|e| e.to_string())?;
    // Fault times count from the run's first SYNC; until it comes they lie far ahead.
    let drives = cell::sim_drives(&cell, cfg, u64::MAX / 2)
        .into_iter()
        .map(|d| SimDrive::new(d).map_err(|e| format!("[plant.cia402] drive: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    // The drives make the actuation delay themselves (transmission type 1).
    let mut dynamics = cell.clone();
    let mut sim = cell.sim().clone();
    sim.actuation_delay_cycles = 0;
    dynamics.plant.sim = Some(sim);
    if let Some(q) = &cell.drive_sim.initial_q {
        dynamics.robot.q0 = q.clone();
    }
    let n = cell.joints();
    let twin = match cell.drive_sim.faults.duplicate_node_joint {
        Some(j) => {
            let config = cell::sim_drives(&cell, cfg, u64::MAX / 2)[j - 1];
            let drive = SimDrive::new(config).map_err(|e| format!("[plant.cia402] drive: {e}"))?;
            Some((j - 1, drive))
        }
        None => None,
    };
    let mut arm = Cell {
        drives,
        twin,
        plant: SimPlant::from_config(&dynamics),
        tau: DVector::zeros(n),
        brake_deceleration: cell.sim().brake_deceleration,
    };
    let _rt = setup_rt(&cell, "drive-sim", &cell.timing.plant)?;
    let stop = stop_flag()?;
    let realtime = cell.timing.mode == LoopMode::Realtime;
    let period_ns = (1e9 / cell.timing.rate_hz).round() as u64;
    let master_lost_ns = u64::from(cfg.drive_consumer_ms) * 1_000_000;

    let started = now_ns();
    arm.measure_initial();
    for d in arm
        .drives
        .iter_mut()
        .chain(arm.twin.as_mut().map(|(_, t)| t))
    {
        d.power_on(started, &mut BusSink::new(&mut bus));
    }
    say!(
        "drive-sim",
        "{} drives on {} (nodes {}), waiting for the master",
        arm.drives.len(),
        cell::interface_name(cfg),
        arm.drives
            .iter()
            .map(|d| d.node().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut service = crate::common::Service::start(|p| format!("{} SYNCs answered", p.cycles))?;
    let (mut syncs, mut by_clock) = (0u64, 0u64);
    let mut allocations = crate::common::AllocationCounter::new();
    let mut last_sync_ns: Option<u64> = None;
    let mut first_sync_ns: Option<u64> = None;
    let mut next_clock_period: Option<u64> = None;
    // Noise: frames a second, from a time after the first SYNC; counted without allocating.
    let faults = &cell.drive_sim.faults;
    let nodes: Vec<_> = arm.drives.iter().map(|d| d.node()).collect();
    let mut noise = faults.noise_per_s.map(|rate| {
        (
            nerve_cia402::noise::Noise::new(&nodes),
            rate / cell.timing.rate_hz,
            0.0f64,
        )
    });
    let noise_from_ns = (faults.noise_from_s * 1e9) as u64;
    // A drive that answers late: every frame it sends held back by the delay line.
    let late_drive = faults.late_joint.map(|j| j - 1);
    let late_at_ns = (faults.late_at_s * 1e9) as u64;
    let mut delay = DelayLine::new((faults.late_by_us.unwrap_or(0.0) * 1e3) as u64);
    // A drive that reboots once, at its time after the first SYNC.
    let mut reboot = faults
        .reboot_joint
        .zip(faults.reboot_at_s)
        .map(|(j, at)| (j - 1, (at * 1e9) as u64));
    let mut noise_sent = [0u64; 16];
    let mut noise_by_joint = vec![0u64; n];
    while !stopped(&stop) {
        let wait = delay
            .next_due_ns()
            .map_or(500_000, |due| due.saturating_sub(now_ns()).min(500_000));
        let _ = bus.wait_readable(Duration::from_nanos(wait));
        let now = now_ns();
        // Late from `late_at_s` after the first SYNC, that SYNC's own answers included.
        let late_now = |first_sync_ns: Option<u64>| {
            late_drive.filter(|_| {
                first_sync_ns.is_some_and(|first| now.saturating_sub(first) >= late_at_ns)
            })
        };
        if let Some((j, at_ns)) = reboot
            && first_sync_ns.is_some_and(|first| now.saturating_sub(first) >= at_ns)
        {
            arm.drives[j].power_on(now, &mut BusSink::new(&mut bus));
            reboot = None;
        }
        while let Ok(Some(r)) = bus.try_receive() {
            if is_sync(&r.frame) {
                // The period that ends at this SYNC (none before the first one).
                if last_sync_ns.is_some() {
                    arm.advance();
                } else {
                    for (d, config) in arm.drives.iter_mut().zip(cell::sim_drives(&cell, cfg, now))
                    {
                        d.set_faults(config.faults);
                    }
                }
                let first = *first_sync_ns.get_or_insert(now);
                if let Some((frames, per_sync, budget)) = noise.as_mut()
                    && now.saturating_sub(first) >= noise_from_ns
                {
                    *budget += *per_sync;
                    while *budget >= 1.0 {
                        *budget -= 1.0;
                        let f = frames.next_frame();
                        let _ = bus.send(&f.frame);
                        noise_sent[f.kind_index] += 1;
                        if let Some(j) = f.drive {
                            noise_by_joint[j] += 1;
                        }
                    }
                }
                syncs += 1;
                if syncs > crate::common::WARMUP_CYCLES {
                    allocations.start();
                }
                service.progress.set_cycles(syncs);
                service.ready();
                last_sync_ns = Some(now);
                next_clock_period = None;
            }
            // Every drive sees every frame, as on a real bus.
            let late = late_now(first_sync_ns);
            for (j, d) in arm.drives.iter_mut().enumerate() {
                if late == Some(j) {
                    let window = d.sync_window_ns();
                    d.on_frame(now, &r.frame, delay.at(now).window(window));
                } else {
                    d.on_frame(now, &r.frame, &mut BusSink::new(&mut bus));
                }
            }
            if let Some((_, twin)) = &mut arm.twin {
                twin.on_frame(now, &r.frame, &mut BusSink::new(&mut bus));
            }
        }
        let late = late_now(first_sync_ns);
        for (j, d) in arm.drives.iter_mut().enumerate() {
            if late == Some(j) {
                let window = d.sync_window_ns();
                d.poll(now, delay.at(now).window(window));
            } else {
                d.poll(now, &mut BusSink::new(&mut bus));
            }
        }
        if let Some((_, twin)) = &mut arm.twin {
            twin.poll(now, &mut BusSink::new(&mut bus));
        }
        delay.flush(now_ns(), &mut BusSink::new(&mut bus));
        // The master is gone: time goes on by the clock, and the drives' own reaction
        // (quick stop after their heartbeat consumer time) brakes the arm.
        if realtime
            && let Some(last) = last_sync_ns
            && now.saturating_sub(last) > master_lost_ns
        {
            let next = next_clock_period.get_or_insert(last + period_ns);
            while *next <= now {
                arm.advance();
                by_clock += 1;
                *next += period_ns;
            }
        }
    }
    let cycle_allocations = allocations.count();
    service.stopping();
    let (q, dq) = arm.plant.state();
    let status = DriveSimStatus {
        syncs,
        periods_after_master_lost: by_clock,
        drives: arm
            .drives
            .iter()
            .enumerate()
            .map(|(j, d)| report(j, &d.status(), started))
            .collect(),
        at_rest: dq.iter().all(|v| *v == 0.0),
        cycle_allocations,
        final_q: q.iter().copied().collect(),
        final_dq: dq.iter().copied().collect(),
        noise: nerve_cia402::noise::Noise::kinds()
            .zip(noise_sent)
            .filter(|(_, n)| *n > 0)
            .collect(),
        noise_by_joint,
        frames_sent_late: delay.delayed,
        tpdos_discarded_by_window: delay.discarded,
    };
    say!(
        "drive-sim",
        "{syncs} SYNCs answered, {by_clock} periods after the master was lost, arm {}",
        if status.at_rest { "at rest" } else { "moving" }
    );
    if let Some(dir) = out {
        write_json(dir, "drive-sim-status.json", &status)?;
    }
    Ok(ExitCode::SUCCESS)
}
