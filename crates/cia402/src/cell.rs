//! A cell config's `[plant.cia402]` and `[drive_sim]` turned into this crate's parameters,
//! and the checks that need the protocol: the bus load at the cell's rate and bitrate, the
//! torque limit against i16 per mille of each drive's rated torque, and each drive's EDS
//! against what the master needs.

use std::time::Duration;

use nerve_can::{BusSpec, UdpMulticastConfig};
use nerve_config::{BusKind, CellConfig, Cia402Config, Problem, StaticTpdo1};

use crate::codec::NodeId;
use crate::drive::{DriveConfig, DriveFaults, EmcyFault, SIM_SERIAL_BASE, StaticMapping};
use crate::eds::{DriveNeeds, Eds, drive_problems};
use crate::factor::SI_VELOCITY_RPM;
use crate::master::{DriveParams, Identity, MasterParams};
use crate::units::{BusLoad, Direction, JointGeometry, JointScaling};

/// The share of the bitrate a cell may use: CAN.md's margin for retransmissions and
/// whatever else is on the bus.
pub const MAX_BUS_LOAD: f64 = 0.8;

/// Device type 0x1000 of a CiA 401 I/O module: what a "not a drive" fault reports.
const IO_MODULE_DEVICE_TYPE: u32 = 0x0000_0191;

/// The cell's `[plant.cia402]`; `None` unless the cell is a CiA 402 cell (validated).
pub fn section(cell: &CellConfig) -> Option<&Cia402Config> {
    cell.plant.cia402.as_ref()
}

/// The bus to open.
pub fn bus_spec(cfg: &Cia402Config) -> BusSpec {
    match cfg.bus {
        BusKind::Socketcan => BusSpec::SocketCan {
            interface: cfg.interface.clone().unwrap_or_default(),
        },
        BusKind::UdpMulticast => {
            let default = UdpMulticastConfig::default();
            BusSpec::UdpMulticast(UdpMulticastConfig {
                group: cfg.group.as_deref().and_then(|g| g.parse().ok()),
                port: cfg.port.unwrap_or(default.port),
                ..default
            })
        }
    }
}

/// The name the bus recorder writes in each candump line.
pub fn interface_name(cfg: &Cia402Config) -> String {
    match cfg.bus {
        BusKind::Socketcan => cfg.interface.clone().unwrap_or_default(),
        BusKind::UdpMulticast => "udp_multicast".into(),
    }
}

fn node(id: u8) -> NodeId {
    NodeId::new(id).expect("validated: 1 to 127")
}

fn geometry(d: &nerve_config::Cia402DriveConfig) -> JointGeometry {
    JointGeometry {
        gear_ratio: d.gear_ratio,
        increments_per_rev: d.increments_per_rev,
        direction: if d.direction < 0 {
            Direction::Negative
        } else {
            Direction::Positive
        },
        offset_rad: d.offset_rad,
    }
}

/// The drive's EDS or DCF, read, when the cell names one.
fn eds_of(d: &nerve_config::Cia402DriveConfig) -> Option<Result<Eds, String>> {
    d.eds.as_deref().map(Eds::load)
}

/// What the drive's 0x1018 must read: its EDS's vendor and product, the cell's serial.
fn identity_of(d: &nerve_config::Cia402DriveConfig, eds: Option<&Eds>) -> Identity {
    let device = eds.map(|e| &e.device);
    Identity {
        vendor: device.and_then(|i| i.vendor_number),
        product: device.and_then(|i| i.product_number),
        serial: d.serial_number,
    }
}

/// The drives' entries in joint order (validation checked one per joint).
pub(crate) fn drives_by_joint(cfg: &Cia402Config) -> Vec<&nerve_config::Cia402DriveConfig> {
    let mut drives: Vec<_> = cfg.drive.iter().collect();
    drives.sort_by_key(|d| d.joint);
    drives
}

/// The master's parameters: the cell's rate, its heartbeats and timeouts, one drive per
/// joint. Drives may take as long as the cell's start timeout to boot: a drive simulator or
/// a cabinet powered after the plant process still counts as a start.
pub fn master_params(cell: &CellConfig, cfg: &Cia402Config) -> MasterParams {
    let limits = cell
        .robot
        .torque_limit
        .as_ref()
        .map(|l| l.resolve(cell.joints()));
    let drives = drives_by_joint(cfg)
        .into_iter()
        .map(|d| {
            // Read once: checked at load, so a file that fails here is none.
            let eds = eds_of(d).and_then(Result::ok);
            DriveParams {
                node: node(d.node),
                geometry: geometry(d),
                expected_rated_torque_mnm: d.rated_torque_mnm,
                torque_limit_nm: limits.as_ref().map(|l| l[d.joint - 1]),
                quick_stop_option: d.quick_stop_option,
                fault_reaction_option: d.fault_reaction_option,
                quick_stop_deceleration_rad_s2: d.quick_stop_deceleration,
                identity: identity_of(d, eds.as_ref()),
                eds,
            }
        })
        .collect();
    let period = Duration::from_secs_f64(1.0 / cell.timing.rate_hz);
    let mut p = MasterParams::new(node(cfg.master_node), period, drives);
    // The synchronous window ends halfway from the plant's torque deadline (nerve-plant's
    // SafetyParams) to the next SYNC, after the last torque command the plant would send.
    let deadline = period.mul_f64(cell.plant.deadline_fraction);
    p.sync_window = (deadline + period) / 2;
    p.realtime = cell.timing.mode == nerve_config::LoopMode::Realtime;
    p.heartbeat_period = Duration::from_millis(cfg.heartbeat_ms.into());
    let mut consumer_ms = u64::from(cfg.drive_consumer_ms);
    if cell.timing.mode == nerve_config::LoopMode::Lockstep {
        // Lockstep runs every process under normal scheduling and a tick may wait up to
        // the lockstep timeout: simulated drives that watched the master's heartbeat at a
        // real cell's 100 ms would stop whenever the scheduler kept one of them waiting.
        let lockstep_ms = (cell.plant.lockstep_timeout_s * 1e3).ceil() as u64;
        consumer_ms = consumer_ms.max(lockstep_ms).min(u64::from(u16::MAX));
    }
    p.drive_consumer_timeout = Duration::from_millis(consumer_ms);
    p.sdo_timeout = Duration::from_millis(cfg.sdo_timeout_ms.into());
    p.operation_enable_timeout = Duration::from_millis(cfg.operation_enable_ms.into());
    p.max_unsent_cycles = cell.plant.max_missed_cycles;
    p.boot_timeout = Duration::from_secs_f64(cell.timing.start_timeout_s);
    p
}

/// The simulated drives of `[drive_sim]`, in joint order, with their faults; the faults'
/// times are counted from `run_start_ns` on the host's clock (the run's first SYNC: the
/// drive simulator sets them again with [`SimDrive::set_faults`](crate::SimDrive::set_faults)
/// once it has seen it).
pub fn sim_drives(cell: &CellConfig, cfg: &Cia402Config, run_start_ns: u64) -> Vec<DriveConfig> {
    let f = &cell.drive_sim.faults;
    let ns = |s: f64| run_start_ns + (s * 1e9).round() as u64;
    drives_by_joint(cfg)
        .into_iter()
        .map(|d| {
            let mut drive = DriveConfig::new(
                node(d.node),
                geometry(d),
                d.rated_torque_mnm
                    .expect("validated: required with [drive_sim]"),
            );
            let this = Some(d.joint);
            drive.faults = DriveFaults {
                silent_at_ns: (f.silent_joint == this)
                    .then(|| f.silent_at_s.map(ns))
                    .flatten(),
                emcy: (f.emcy_joint == this)
                    .then(|| {
                        Some(EmcyFault {
                            at_ns: ns(f.emcy_at_s?),
                            code: f.emcy_code?,
                        })
                    })
                    .flatten(),
                warning: (f.warning_joint == this)
                    .then(|| {
                        Some(EmcyFault {
                            at_ns: ns(f.warning_at_s?),
                            code: f.warning_code?,
                        })
                    })
                    .flatten(),
                tpdo_drop_fraction: f.tpdo_drop_fraction,
                drop_seed: d.node as u64,
                reject_mode_cst: f.reject_mode_joint == this,
                pdos: f.pdos,
                boot_fault: (f.boot_fault_joint == this)
                    .then_some(f.boot_fault_code)
                    .flatten(),
                fault_reset_refused: f.boot_fault_joint == this && f.fault_reset_refused,
                ignore_at_ns: (f.ignore_joint == this)
                    .then(|| f.ignore_at_s.map(ns))
                    .flatten(),
                brake_slips_at_ns: (f.brake_slip_joint == this)
                    .then(|| f.brake_slip_at_s.map(ns))
                    .flatten(),
                enable_delay_ns: match (f.slow_enable_joint == this, f.slow_enable_ms) {
                    (true, Some(ms)) => (ms * 1e6).round() as u64,
                    _ => 0,
                },
                busy_sdo_answers: if f.busy_joint == this {
                    f.busy_sdo_answers
                } else {
                    0
                },
                max_torque_per_mille: (f.max_torque_joint == this)
                    .then_some(f.max_torque_per_mille)
                    .flatten(),
                polarity: if f.polarity_joint == this {
                    f.polarity
                } else {
                    0
                },
                encoder_increments: None,
                gear: (f.drive_gear_joint == this)
                    .then_some(f.drive_gear)
                    .flatten(),
                velocity_unit: (f.rpm_joint == this).then_some(SI_VELOCITY_RPM),
                without_unit_objects: false,
                sync_counter_overflow: 0,
                guarding_only: f.guarding_joint == this,
                static_tpdo1: (f.static_tpdo1_joint == this).then(|| {
                    match f.static_tpdo1.unwrap_or(StaticTpdo1::AsTheCellNeeds) {
                        StaticTpdo1::AsTheCellNeeds => StaticMapping::AsTheCellNeeds,
                        StaticTpdo1::WithoutTorque => StaticMapping::WithoutTorque,
                        StaticTpdo1::OtherOrder => StaticMapping::OtherOrder,
                    }
                }),
            };
            drive.sync_timeout_ns = cell
                .drive_sim
                .sync_timeout_ms
                .map(|ms| (ms * 1e6).round() as u64);
            if f.not_a_drive_joint == this {
                drive.device_type = IO_MODULE_DEVICE_TYPE;
            }
            // The serial the cell states is the one its drive has, unless they were swapped.
            let serial_of = |other: &nerve_config::Cia402DriveConfig| {
                other
                    .serial_number
                    .unwrap_or(SIM_SERIAL_BASE + u32::from(other.node))
            };
            let wired = match (f.swap_serials, d.joint) {
                (true, 1) => 2,
                (true, 2) => 1,
                (_, j) => j,
            };
            if let Some(other) = cfg.drive.iter().find(|other| other.joint == wired) {
                drive.identity[3] = serial_of(other);
            }
            drive
        })
        .collect()
}

/// The drive's max torque (0x6072, per mille of the rated torque, as its EDS gives it)
/// below the cell's torque limit: the drive would clip what the plant lets through, and
/// nobody would know.
fn max_torque_problem(
    eds: &Eds,
    d: &nerve_config::Cia402DriveConfig,
    limits: Option<&Vec<f64>>,
) -> Option<String> {
    let at = crate::objects::MAX_TORQUE;
    let max = eds.get(at)?.integer(Some(d.node)).ok()??;
    let rated = match d.rated_torque_mnm {
        Some(r) => r,
        None => u32::try_from(
            eds.get(crate::objects::MOTOR_RATED_TORQUE)?
                .integer(None)
                .ok()??,
        )
        .ok()?,
    };
    let limit = *limits?.get(d.joint.wrapping_sub(1))?;
    let per_mille = JointScaling::new(geometry(d), rated)
        .ok()?
        .check_torque_limit(limit)
        .ok()?;
    (i64::from(per_mille) > max).then(|| {
        format!(
            "{at} max torque is {max} per mille of the rated torque ({rated} mN m) by its \
             DefaultValue, and robot.torque_limit of joint {} ({limit} N m) is {per_mille} per \
             mille: the drive would clip it silently",
            d.joint
        )
    })
}

/// What only the protocol can check about a CiA 402 cell: the bus load at its rate and
/// bitrate, and each drive's torque limit in i16 per mille of its rated torque (for drives
/// whose rated torque the cell states). Empty for other cells.
pub fn problems(cell: &CellConfig) -> Vec<Problem> {
    let Some(cfg) = section(cell) else {
        return Vec::new();
    };
    let mut problems = Vec::new();
    if let Err(e) = BusLoad::check(
        cfg.drive.len(),
        cell.timing.rate_hz,
        cfg.bitrate,
        MAX_BUS_LOAD,
    ) {
        problems.push(Problem::new("plant.cia402.bitrate", e.to_string()));
    }
    let limits = cell
        .robot
        .torque_limit
        .as_ref()
        .map(|l| l.resolve(cell.joints()));
    for (i, d) in cfg.drive.iter().enumerate() {
        let key = format!("plant.cia402.drive[{i}].eds");
        match eds_of(d) {
            None => {}
            Some(Err(e)) => problems.push(Problem::new(&key, e)),
            Some(Ok(eds)) => {
                let needs = DriveNeeds {
                    node: d.node,
                    writes_quick_stop_option: d.quick_stop_option.is_some(),
                    writes_fault_reaction_option: d.fault_reaction_option.is_some(),
                    writes_quick_stop_deceleration: d.quick_stop_deceleration.is_some(),
                    bitrate: cfg.bitrate,
                };
                let file = d
                    .eds
                    .as_deref()
                    .unwrap_or(std::path::Path::new(""))
                    .display();
                let clipped = max_torque_problem(&eds, d, limits.as_ref());
                for p in drive_problems(&eds, &needs).into_iter().chain(clipped) {
                    problems.push(Problem::new(
                        &key,
                        format!("joint {} (node {}): {file}: {p}", d.joint, d.node),
                    ));
                }
            }
        }
        if let Some(a) = d.quick_stop_deceleration
            && geometry(d).acceleration_to_increments_per_s2(a).is_none()
        {
            problems.push(Problem::new(
                format!("plant.cia402.drive[{i}].quick_stop_deceleration"),
                format!(
                    "joint {}: {a} rad/s^2 must be positive and, in increments/s^2 at the \
                     motor (gear {} x {} increments/rev), fit 0x6085's u32",
                    d.joint, d.gear_ratio, d.increments_per_rev
                ),
            ));
        }
        let (Some(rated), Some(limits)) = (d.rated_torque_mnm, &limits) else {
            continue;
        };
        let Some(limit) = limits.get(d.joint.wrapping_sub(1)) else {
            continue;
        };
        let check =
            JointScaling::new(geometry(d), rated).and_then(|s| s.check_torque_limit(*limit));
        if let Err(e) = check {
            problems.push(Problem::new(
                format!("plant.cia402.drive[{i}].rated_torque_mnm"),
                format!("robot.torque_limit of joint {}: {e}", d.joint),
            ));
        }
    }
    problems
}
