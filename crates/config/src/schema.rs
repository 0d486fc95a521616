//! The file's shape. Field docs are the reference for cell authors (README points here).

use serde::Deserialize;

pub use crate::per_axis::PerAxis;

/// A whole cell: robot, plant, controller, trajectory, loop and output settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    /// The cell's name: the config file's stem (not a key in the file).
    #[serde(skip)]
    pub name: String,
    pub robot: RobotConfig,
    #[serde(default)]
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    /// What the cell does on its own: a trajectory, or (absent) hold the measured pose until
    /// a client commands.
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// The limits every reference is generated within, and how a run starts.
    #[serde(default)]
    pub motion: Option<MotionConfig>,
    /// Clients: who may command the cell, how long a silent one keeps control, a script.
    #[serde(default)]
    pub commands: CommandsConfig,
    #[serde(rename = "loop")]
    pub timing: LoopConfig,
    #[serde(default)]
    pub output: OutputConfig,
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    #[serde(default)]
    pub ipc: IpcConfig,
    /// Fault injection, for tests and drills.
    #[serde(default)]
    pub faults: FaultsConfig,
    /// Simulated drives (`nerve drive-sim`) for a CiA 402 cell.
    #[serde(default)]
    pub drive_sim: DriveSimConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotModel {
    /// The paper's analytic two-link arm (point masses at the link tips).
    TwoLink,
    /// A planar chain of `mass.len()` links.
    PlanarChain,
    /// A spatial arm from a URDF file (`urdf`, `tip`): its joints, inertials and limits.
    Urdf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkShapeConfig {
    /// Point mass at the distal end of each link.
    #[default]
    PointMass,
    /// Thin uniform rods.
    Uniform,
}

/// The real robot (what the plant simulates).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub model: RobotModel,
    /// Mass distribution of a planar chain (the two-link model is always point masses).
    #[serde(default)]
    pub links: LinkShapeConfig,
    /// Link masses, kg, base to tip (planar models).
    #[serde(default)]
    pub mass: Vec<f64>,
    /// Link lengths, m (planar models).
    #[serde(default)]
    pub length: Vec<f64>,
    /// model = "urdf": the URDF file (relative to the config file that names it). Read at
    /// load: its moving joints are the cell's, in the file's depth-first order; its
    /// effort, velocity and position limits are the defaults of `torque_limit`,
    /// `supervisor.max_joint_velocity` and `joint_limits`, which may tighten them, never
    /// loosen them.
    #[serde(default)]
    pub urdf: Option<std::path::PathBuf>,
    /// model = "urdf": the link whose origin is the tip (the task space's point).
    #[serde(default)]
    pub tip: Option<String>,
    /// The arm read from `urdf` at load (not a key in the file).
    #[serde(skip)]
    pub arm: Option<nerve_model::urdf::UrdfArm>,
    /// Gravitational acceleration, m/s^2: along -y for planar models, along the URDF
    /// world's -z for model = "urdf".
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Initial joint angles, rad (q1 from the horizontal, the others relative).
    pub q0: Vec<f64>,
    /// Initial joint rates, rad/s (default zero).
    #[serde(default)]
    pub dq0: Option<Vec<f64>>,
    /// Hardware torque limit per joint, N m: the plant clamps whatever the controller sends.
    #[serde(default)]
    pub torque_limit: Option<PerAxis>,
    /// The most the applied torque may change from one tick to the next, N m per tick per
    /// joint: the plant slews every command towards the controller's, after the clamp.
    #[serde(default)]
    pub torque_rate_limit: Option<PerAxis>,
    /// The range each joint may be commanded to, rad, as `[lower, upper]` per joint: a
    /// target outside it is refused before it reaches the motion generator.
    #[serde(default)]
    pub joint_limits: Option<Vec<[f64; 2]>>,
    /// Whether `joint_limits` are the URDF's less the command margin, filled at load (not a
    /// key in the file): the arm may then stand in the margin, inside the URDF's limits.
    #[serde(skip)]
    pub joint_limits_from_urdf: bool,
}

fn default_gravity() -> f64 {
    9.81
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdapterKind {
    /// The built-in simulator, configured in `[plant.sim]`.
    #[default]
    Sim,
    /// CANopen CiA 402 drives in cyclic synchronous torque mode, configured in
    /// `[plant.cia402]`.
    Cia402,
}

/// The plant process: which adapter drives the joints, and the loop-safety policy the plant
/// applies whatever the adapter is.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    #[serde(default)]
    pub adapter: AdapterKind,
    /// The simulator (adapter = "sim"; also the dynamics a drive simulator moves). Absent:
    /// the defaults of [`SimConfig`].
    #[serde(default)]
    pub sim: Option<SimConfig>,
    /// The drives and their bus (adapter = "cia402").
    #[serde(default)]
    pub cia402: Option<Cia402Config>,
    /// Consecutive missing or late torques that latch a safe stop.
    #[serde(default = "default_max_missed")]
    pub max_missed_cycles: u32,
    /// While torques are missing the plant blends from the last torque it took to its hold
    /// law (gravity at the measured pose, less M(q) dq / `miss_damping_s`) with this time
    /// constant, s: a light joint is not pushed by a stale torque until the stop.
    #[serde(default = "default_miss_fade")]
    pub miss_fade_s: f64,
    /// The hold law's braking time constant, s (about the acceleration -dq / this it
    /// commands). Absent: 50 ms, or the fewest periods the cell's actuation delay allows
    /// where that is longer ([`CellConfig::miss_damping_s`]).
    #[serde(default)]
    pub miss_damping_s: Option<f64>,
    /// The torque for tick k must arrive by t_k + deadline_fraction * T.
    #[serde(default = "default_deadline_fraction")]
    pub deadline_fraction: f64,
    /// The share of that torque window the adapter may take to measure (drives: the SYNC
    /// to the last TPDO); the controller keeps the rest. A drive slower than a quarter of
    /// the window needs more, and its cell says so here.
    #[serde(default = "default_measure_fraction")]
    pub measure_fraction: f64,
    /// How long the plant goes on after a safe stop (braking, then holding) before it ends.
    #[serde(default = "default_safe_stop_hold")]
    pub safe_stop_hold_s: f64,
    /// Lockstep: how long the plant waits for a torque or verdict before a safe stop.
    #[serde(default = "default_lockstep_timeout")]
    pub lockstep_timeout_s: f64,
    /// A run that ends (its duration, SIGTERM, Ctrl-C) first brings the arm to rest under
    /// control; if it is not at rest this long after the end began, the adapter's safe stop
    /// takes over (`end_timeout`).
    #[serde(default = "default_end_timeout")]
    pub end_timeout_s: f64,
    /// At rest: every joint slower than this, rad/s ...
    #[serde(default = "default_rest_velocity")]
    pub rest_velocity: f64,
    /// ... for this long in a row, s; then the run ends.
    #[serde(default = "default_rest_hold")]
    pub rest_hold_s: f64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            adapter: AdapterKind::Sim,
            sim: None,
            cia402: None,
            max_missed_cycles: default_max_missed(),
            miss_fade_s: default_miss_fade(),
            miss_damping_s: None,
            deadline_fraction: default_deadline_fraction(),
            measure_fraction: default_measure_fraction(),
            safe_stop_hold_s: default_safe_stop_hold(),
            lockstep_timeout_s: default_lockstep_timeout(),
            end_timeout_s: default_end_timeout(),
            rest_velocity: default_rest_velocity(),
            rest_hold_s: default_rest_hold(),
        }
    }
}

/// The simulator: integration, the scenario (friction, disturbances, payload changes), its
/// safe-stop brake and the actuation delay of the drives it stands in for.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// RK4 sub-steps per control period.
    #[serde(default = "default_substeps")]
    pub substeps: u32,
    #[serde(default)]
    pub friction: Option<FrictionConfig>,
    #[serde(default)]
    pub disturbance: Vec<DisturbanceConfig>,
    #[serde(default)]
    pub payload: Vec<PayloadConfig>,
    /// Safe-stop brake: every joint decelerates at this rate, rad/s^2, until it stands, and is
    /// then held.
    #[serde(default = "default_brake_deceleration")]
    pub brake_deceleration: f64,
    /// The torque computed from s_k is applied d periods later: over [t_k+d, t_k+d+1]. A drive
    /// in cyclic synchronous mode with transmission type 1 has d = 1 (shared/CAN.md); the
    /// joints get zero torque until the first command arrives.
    #[serde(default)]
    pub actuation_delay_cycles: u32,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            substeps: default_substeps(),
            friction: None,
            disturbance: Vec::new(),
            payload: Vec::new(),
            brake_deceleration: default_brake_deceleration(),
            actuation_delay_cycles: 0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BusKind {
    /// A Linux SocketCAN interface (`interface`, e.g. "can0").
    Socketcan,
    /// python-can's virtual bus over UDP multicast (`group`, `port`), for simulated drives.
    UdpMulticast,
}

/// The CiA 402 master: its bus and one drive per joint.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cia402Config {
    pub bus: BusKind,
    /// SocketCAN interface.
    #[serde(default)]
    pub interface: Option<String>,
    /// udp_multicast group (default python-can's IPv6 group, then its IPv4 one).
    #[serde(default)]
    pub group: Option<String>,
    /// udp_multicast port (default python-can's 43113).
    #[serde(default)]
    pub port: Option<u16>,
    /// The bus's bitrate, bit/s: the cell's bus load is checked against it.
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// The master's own node id (its heartbeat, which the drives watch).
    #[serde(default = "default_master_node")]
    pub master_node: u8,
    /// How often the master sends its heartbeat, ms.
    #[serde(default = "default_master_heartbeat")]
    pub heartbeat_ms: u32,
    /// How long a drive waits for the master's heartbeat before it quick-stops by itself
    /// (0x1016), ms; must exceed `heartbeat_ms`.
    #[serde(default = "default_drive_consumer")]
    pub drive_consumer_ms: u32,
    /// How long the master waits for an SDO answer, ms.
    #[serde(default = "default_sdo_timeout")]
    pub sdo_timeout_ms: u32,
    /// How long a drive may take to show operation enabled after the first torque (the
    /// start ends switched on; the first torque enables), brake release included, ms. Until
    /// then the controller's torque moves nothing, so it is short.
    #[serde(default = "default_operation_enable")]
    pub operation_enable_ms: u32,
    /// At the end of a run, once the drives are disabled, how long the master goes on
    /// watching every joint, ms (0: not watched): a joint the cell says is held by a brake
    /// (`holding_brake`) that moves more than `brake_slip_rad` fails the run's end.
    #[serde(default = "default_brake_check")]
    pub brake_check_ms: u32,
    #[serde(default = "default_brake_slip")]
    pub brake_slip_rad: f64,
    pub drive: Vec<Cia402DriveConfig>,
}

/// One joint's drive.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cia402DriveConfig {
    /// Joint number, from 1.
    pub joint: usize,
    /// CANopen node id, 1 to 127.
    pub node: u8,
    /// Motor revolutions per joint revolution.
    pub gear_ratio: f64,
    /// Encoder increments per motor revolution.
    pub increments_per_rev: u32,
    /// +1 or -1: the sign between motor and joint.
    #[serde(default = "default_direction")]
    pub direction: i8,
    /// Joint angle at increment 0, rad.
    #[serde(default)]
    pub offset_rad: f64,
    /// The motor's rated torque (0x6076), mN m: start refuses a drive that reports another;
    /// required for a simulated drive, which reports it.
    #[serde(default)]
    pub rated_torque_mnm: Option<u32>,
    /// CiA 402 quick stop option code (0x605A), written at start: what the drive does on
    /// the plant's safe stop (6: quick stop ramp, then stay in quick stop active, holding).
    /// Absent: the drive's own, read and reported at start.
    #[serde(default)]
    pub quick_stop_option: Option<i16>,
    /// CiA 402 fault reaction option code (0x605E), written at start: what the drive does
    /// when it faults (0: the motor free to rotate; 2: quick stop ramp). Absent: the
    /// drive's own, read and reported.
    #[serde(default)]
    pub fault_reaction_option: Option<i16>,
    /// The quick stop ramp (0x6085), rad/s^2 at the joint, written at start in the drive's
    /// increments/s^2 at the motor: how hard the arm is braked on a safe stop (quick stop
    /// options 2 and 6). Absent: the drive's own, read and reported at start.
    #[serde(default)]
    pub quick_stop_deceleration: Option<f64>,
    /// The drive's EDS or DCF (CiA 306), relative to the config file that names it: read
    /// at load and held against what the master needs (objects, data types, access, PDO
    /// mapping, a static mapping's contents, the bitrate) before anything is sent; start
    /// then sends nothing to an object the file says the drive does not have.
    #[serde(default)]
    pub eds: Option<std::path::PathBuf>,
    /// The joint has a holding brake that holds it once its drive is disabled (checked at
    /// the end of every run, `plant.cia402.brake_check_ms`). A joint without one is not
    /// held by anything once the run ends: under gravity it falls, and the end says so.
    #[serde(default)]
    pub holding_brake: bool,
    /// The drive's serial number (0x1018:04), checked at start: two drives of one model
    /// swapped between joints (or one replaced) fail the start instead of being driven.
    /// The vendor-ID and product code are checked against the EDS's, where it names them.
    #[serde(default)]
    pub serial_number: Option<u32>,
}

fn default_bitrate() -> u32 {
    1_000_000
}
fn default_master_node() -> u8 {
    127
}
fn default_master_heartbeat() -> u32 {
    20
}
fn default_drive_consumer() -> u32 {
    100
}
fn default_operation_enable() -> u32 {
    200
}
fn default_sdo_timeout() -> u32 {
    100
}
fn default_brake_check() -> u32 {
    300
}
fn default_brake_slip() -> f64 {
    2e-3
}
fn default_direction() -> i8 {
    1
}

/// `nerve drive-sim`: simulated CiA 402 drives for a cell with adapter = "cia402".
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSimConfig {
    /// `nerve run` starts the drive simulator as a fourth process.
    #[serde(default)]
    pub enabled: bool,
    /// Where the simulated arm stands when the drives power on, rad per joint (default
    /// `robot.q0`): a real arm stands wherever it was left.
    #[serde(default)]
    pub initial_q: Option<Vec<f64>>,
    /// The simulated drives' SYNC monitoring, ms (absent: none): a gap in the master's SYNCs
    /// longer than this raises EMCY 0x8100 and the drive's 0x6007 reaction (quick stop),
    /// as a CANopenNode drive does at 1.5 periods (which this machine's stalls would trip).
    #[serde(default)]
    pub sync_timeout_ms: Option<f64>,
    #[serde(default)]
    pub faults: DriveSimFaults,
}

/// What goes wrong with the simulated drives, and when.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSimFaults {
    /// This joint's drive stops answering at `silent_at_s`.
    #[serde(default)]
    pub silent_joint: Option<usize>,
    #[serde(default)]
    pub silent_at_s: Option<f64>,
    /// This joint's drive faults with EMCY `emcy_code` at `emcy_at_s`.
    #[serde(default)]
    pub emcy_joint: Option<usize>,
    #[serde(default)]
    pub emcy_at_s: Option<f64>,
    #[serde(default)]
    pub emcy_code: Option<u16>,
    /// This joint's drive warns with EMCY `warning_code` (0x4310, say: temperature) at
    /// `warning_at_s` and goes on, sending the all-clear (0x0000) 0.5 s later.
    #[serde(default)]
    pub warning_joint: Option<usize>,
    #[serde(default)]
    pub warning_at_s: Option<f64>,
    #[serde(default)]
    pub warning_code: Option<u16>,
    /// The simulated drives of joints 1 and 2 have each other's serial numbers (as if
    /// swapped when the cell was wired).
    #[serde(default)]
    pub swap_serials: bool,
    /// Fraction (0 to 1) of SYNCs whose TPDOs every drive drops (deterministic).
    #[serde(default)]
    pub tpdo_drop_fraction: f64,
    /// This joint's drive refuses mode 10 (cyclic synchronous torque).
    #[serde(default)]
    pub reject_mode_joint: Option<usize>,
    /// This joint's device is not a CiA 402 drive (0x1000 reads an I/O module, 401).
    #[serde(default)]
    pub not_a_drive_joint: Option<usize>,
    /// RPDOs and TPDOs every drive has, each (1 to 4; default 4): those beyond do not
    /// exist, as CiA 301 leaves their number to the device. The cell uses RPDO1, TPDO1 and
    /// TPDO2.
    #[serde(default)]
    pub pdos: Option<u8>,
    /// This joint's drive has TPDO1's mapping fixed (read only), as `static_tpdo1` says.
    #[serde(default)]
    pub static_tpdo1_joint: Option<usize>,
    /// `"as_the_cell_needs"` (statusword, position, torque: nerve's layout, the default),
    /// `"other_order"` (position, torque, statusword) or `"without_torque"` (statusword and
    /// position only).
    #[serde(default)]
    pub static_tpdo1: Option<StaticTpdo1>,
    /// Frames a second of noise on the bus from `noise_from_s` (after the first SYNC):
    /// frames the master must count and leave alone (nerve_cia402::noise: TPDOs of the
    /// wrong length, unsolicited SDO responses, bad heartbeats, strangers' frames, ...).
    #[serde(default)]
    pub noise_per_s: Option<f64>,
    #[serde(default)]
    pub noise_from_s: f64,
    /// This joint's drive answers `late_by_us` late (every frame it sends) from `late_at_s`
    /// after the first SYNC on: a drive that needs more of the period than the cell allows.
    #[serde(default)]
    pub late_joint: Option<usize>,
    #[serde(default)]
    pub late_by_us: Option<f64>,
    #[serde(default)]
    pub late_at_s: f64,
    /// A second device answers as this joint's drive (the same node id): it hears and
    /// answers everything that drive does.
    #[serde(default)]
    pub duplicate_node_joint: Option<usize>,
    /// This joint's drive powers on in fault with EMCY code `boot_fault_code` latched (a
    /// fault it kept from before); with `fault_reset_refused` a fault reset leaves it there.
    #[serde(default)]
    pub boot_fault_joint: Option<usize>,
    #[serde(default)]
    pub boot_fault_code: Option<u16>,
    #[serde(default)]
    pub fault_reset_refused: bool,
    /// This joint's drive reboots (powers on again) at `reboot_at_s` after the first SYNC.
    #[serde(default)]
    pub reboot_joint: Option<usize>,
    #[serde(default)]
    pub reboot_at_s: Option<f64>,
    /// This joint's drive, still in operation enabled, ignores the target torque from
    /// `ignore_at_s` after the first SYNC on (statusword bit 12 clear; it holds the joint by
    /// its brake), as a drive whose internal source took over does.
    #[serde(default)]
    pub ignore_joint: Option<usize>,
    #[serde(default)]
    pub ignore_at_s: Option<f64>,
    /// This joint's drive answers its first `busy_sdo_answers` SDO requests with abort
    /// 0x08000022 (busy in its present state, as while a brake releases).
    #[serde(default)]
    pub busy_joint: Option<usize>,
    #[serde(default)]
    pub busy_sdo_answers: u32,
    /// This joint's drive takes `slow_enable_ms` from the first enable operation to
    /// operation enabled (a brake that releases slowly), switched on until then.
    #[serde(default)]
    pub slow_enable_joint: Option<usize>,
    #[serde(default)]
    pub slow_enable_ms: Option<f64>,
    /// This joint's drive was left with max torque (0x6072) `max_torque_per_mille` (per
    /// mille of its rated torque), and clips every target torque to it.
    #[serde(default)]
    pub max_torque_joint: Option<usize>,
    #[serde(default)]
    pub max_torque_per_mille: Option<u16>,
    /// This joint's drive was left with polarity (0x607E) `polarity` (bit 7 position, bit 6
    /// velocity inverted), and reports them so.
    #[serde(default)]
    pub polarity_joint: Option<usize>,
    #[serde(default)]
    pub polarity: u8,
    /// This joint's drive has no heartbeat consumer (0x1016): it watches the master by node
    /// guarding (0x100C, 0x100D) instead.
    #[serde(default)]
    pub guarding_joint: Option<usize>,
    /// This joint's drive was left with velocity in rev/min (0x60A9 = 0x00B44700) and
    /// reports velocity actual (0x606C) so.
    #[serde(default)]
    pub rpm_joint: Option<usize>,
    /// This joint's drive was left applying a gear of its own (0x6091 = `drive_gear`:1, the
    /// feed constant one motor revolution), and reports positions and velocities in units
    /// of `drive_gear` increments.
    #[serde(default)]
    pub drive_gear_joint: Option<usize>,
    #[serde(default)]
    pub drive_gear: Option<u32>,
    /// This joint's holding brake stops holding at `brake_slip_at_s` after the first SYNC:
    /// from then on, whenever its drive's power stage is off, the joint moves under gravity.
    #[serde(default)]
    pub brake_slip_joint: Option<usize>,
    #[serde(default)]
    pub brake_slip_at_s: Option<f64>,
}

/// A fixed TPDO1 mapping of a simulated drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StaticTpdo1 {
    AsTheCellNeeds,
    WithoutTorque,
    OtherOrder,
}

fn default_max_missed() -> u32 {
    3
}
fn default_miss_fade() -> f64 {
    0.005
}
fn default_measure_fraction() -> f64 {
    0.25
}
fn default_deadline_fraction() -> f64 {
    0.8
}
fn default_brake_deceleration() -> f64 {
    20.0
}
fn default_safe_stop_hold() -> f64 {
    1.0
}
fn default_lockstep_timeout() -> f64 {
    2.0
}
fn default_end_timeout() -> f64 {
    5.0
}
fn default_rest_velocity() -> f64 {
    0.01
}
fn default_rest_hold() -> f64 {
    0.1
}

fn default_substeps() -> u32 {
    4
}

/// Joint friction tau_f = viscous dq + coulomb sign(dq), opposing the motion.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionConfig {
    /// N m s/rad per joint.
    #[serde(default)]
    pub viscous: Option<PerAxis>,
    /// N m per joint.
    #[serde(default)]
    pub coulomb: Option<PerAxis>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceKind {
    /// `value` at all times.
    Constant,
    /// 0 before `at_s`, `value` from then on.
    Step,
    /// `amplitude * sin(omega_rad_s * t + phase_rad)`.
    Sine,
}

/// An external torque added to one joint, evaluated continuously inside the integrator.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Joint number, from 1.
    pub joint: usize,
    pub kind: DisturbanceKind,
    /// N m (constant, step).
    #[serde(default)]
    pub value: Option<f64>,
    /// s (step).
    #[serde(default)]
    pub at_s: Option<f64>,
    /// N m (sine).
    #[serde(default)]
    pub amplitude: Option<f64>,
    /// rad/s (sine).
    #[serde(default)]
    pub omega_rad_s: Option<f64>,
    /// rad (sine, default 0).
    #[serde(default)]
    pub phase_rad: Option<f64>,
}

/// A link's mass changes at a time (a payload picked up or dropped); it takes effect at the
/// first control tick at or after `at_s`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadConfig {
    pub at_s: f64,
    /// Link number, from 1.
    pub link: usize,
    /// The link's new mass, kg.
    pub mass: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// The paper's adaptive RBF neural-network controller (eqs. 10-13).
    Rbf,
    /// tau = Kp e + Kd de.
    Pd,
    /// PD plus the nominal model's gravity.
    PdGravity,
    /// Nominal-model computed torque in sliding-variable form:
    /// M ddxr + C dxr + G + K r (+ robust term).
    ComputedTorque,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Space {
    /// End-effector position (two-joint arms).
    Task,
    /// Joint angles (any number of joints).
    Joint,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobustKind {
    #[default]
    None,
    /// ks sign(r).
    Sign,
    /// ks sat(r / phi): a boundary layer of width phi.
    BoundaryLayer,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    pub kind: ControllerKind,
    pub space: Space,
    /// Sliding-surface slope Lambda, per axis (rbf, computed_torque).
    #[serde(default)]
    pub lambda: Option<PerAxis>,
    /// Gain K on r, per axis (rbf, computed_torque).
    #[serde(default)]
    pub k: Option<PerAxis>,
    /// Robust term (rbf, computed_torque).
    #[serde(default)]
    pub robust: RobustKind,
    /// Robust gain ks, per axis (a light wrist's may be far below a shoulder's: the
    /// boundary layer's slope ks / phi counts like a gain on r).
    #[serde(default)]
    pub ks: Option<PerAxis>,
    /// Boundary-layer width phi (robust = "boundary_layer").
    #[serde(default)]
    pub phi: Option<f64>,
    /// Proportional gain per axis (pd, pd_gravity).
    #[serde(default)]
    pub kp: Option<PerAxis>,
    /// Derivative gain per axis (pd, pd_gravity).
    #[serde(default)]
    pub kd: Option<PerAxis>,
    /// The RBF networks (rbf).
    #[serde(default)]
    pub rbf: Option<RbfConfig>,
    /// The controller's idea of the robot, where it differs from `[robot]` (model mismatch).
    /// Used by the model-based controllers and by every task-space controller's kinematics.
    #[serde(default)]
    pub nominal: Option<NominalConfig>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkInputs {
    /// s = x, z = [x; dx] (the textbook's choice).
    Task,
    /// s = q, z = [q; dq] (as the paper writes it).
    Joint,
}

/// Where the Gaussians of the networks sit and how wide they are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// The textbook's: `position_centres` / `velocity_centres` spread evenly, one value per
    /// node shared by every coordinate (the centres lie on the diagonal of the input box), one
    /// width `width` for all.
    #[default]
    Fixed,
    /// From the task: each input coordinate's box is the range the reference trajectory covers
    /// over the run, widened by `margin` of itself on both sides; the centres fill the box as a
    /// lattice (every coordinate still takes `nodes` evenly spaced values, but in a different
    /// order per coordinate, so the centres spread over the box instead of its diagonal), and
    /// each coordinate's width is `width_per_spacing` times the centres' spacing along it.
    /// `position_centres`, `velocity_centres` and `width` are not used (a cell that extends
    /// a fixed-placement cell inherits them).
    Auto,
}

/// The three networks of the GL-matrix form: Mx_hat (theta), Cx_hat (alpha), Gx_hat (beta).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbfConfig {
    /// Hidden nodes per network.
    pub nodes: usize,
    #[serde(default)]
    pub placement: Placement,
    /// Basis width b in h(v) = exp(-|v - c|^2 / b^2) (placement = "fixed").
    #[serde(default)]
    pub width: Option<f64>,
    pub inputs: NetworkInputs,
    /// Centres of the position inputs spread evenly over [from, to], one value per node,
    /// shared by every position coordinate (placement = "fixed").
    #[serde(default)]
    pub position_centres: Option<[f64; 2]>,
    /// The same for the velocity inputs of the C network (placement = "fixed").
    #[serde(default)]
    pub velocity_centres: Option<[f64; 2]>,
    /// placement = "auto": each input's range is widened by this fraction of itself on both
    /// sides, so the start and the transients off the reference stay covered (default 0.25).
    #[serde(default)]
    pub margin: Option<f64>,
    /// placement = "auto": each width as a multiple of the centre spacing (default 1).
    #[serde(default)]
    pub width_per_spacing: Option<f64>,
    /// Adaptation gain Gamma of the M network.
    pub gain_m: f64,
    /// Adaptation gain Q of the C network.
    pub gain_c: f64,
    /// Adaptation gain N of the G network.
    pub gain_g: f64,
    /// Where the G network starts: `"nominal"` (its weights set at the first state so that
    /// G_hat there is the nominal model's gravity, the least change from zero that does it:
    /// an arm standing under gravity gets its holding torque from the first tick), or
    /// `"zero"` (the paper: every weight starts at zero, so the first torques ignore
    /// gravity).
    #[serde(default)]
    pub initial_gravity: InitialGravity,
    /// sigma-modification: d(w) gets -gain * leakage * w (0 = off).
    #[serde(default)]
    pub leakage: f64,
    /// Weight-norm projection: each network's weights are scaled back onto this Frobenius
    /// norm when they exceed it (absent = off).
    #[serde(default)]
    pub max_weight_norm: Option<f64>,
    /// [lo, hi]: keep M_hat symmetric and between lo and hi times the nominal inertia (the
    /// controller's model of M in its space: `[robot]` with `[controller.nominal]`), so it
    /// stays a mass matrix: the M network adapts symmetrically, and whenever M_hat leaves the
    /// band its weights are projected back (nerve-control's `rbf` docs give the reasoning).
    /// 0 < lo < hi; lo <= 1 <= hi unless the nominal model is known to be off. Absent = off,
    /// as in the paper.
    #[serde(default)]
    pub inertia_bounds: Option<[f64; 2]>,
}

/// The G network's weights at the first state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialGravity {
    /// Fitted to the nominal gravity at the measured pose.
    #[default]
    Nominal,
    /// Zero, as in the paper.
    Zero,
}

/// Default of `[controller.rbf] margin`.
pub const DEFAULT_PLACEMENT_MARGIN: f64 = 0.25;
/// Default of `[controller.rbf] width_per_spacing`.
pub const DEFAULT_WIDTH_PER_SPACING: f64 = 1.0;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalConfig {
    #[serde(default)]
    pub mass: Option<Vec<f64>>,
    #[serde(default)]
    pub length: Option<Vec<f64>>,
    #[serde(default)]
    pub gravity: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryKind {
    /// Hold the measured pose (coming to rest within `[motion]` if the arm moves) until a
    /// client commands: a service's cell (the default when `[trajectory]` is absent).
    #[default]
    Hold,
    /// Task-space circle: centre + radius (cos 2 pi f t, sin 2 pi f t).
    Circle,
    /// Joint-space sinusoids: offset + amplitude sin(2 pi f t + phase).
    JointSine,
    /// Minimum-jerk move from `start` to `goal` in the controller's space, then hold.
    MinJerk,
}

#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    #[serde(default)]
    pub kind: TrajectoryKind,
    /// Circle centre, m.
    #[serde(default)]
    pub centre: Option<[f64; 2]>,
    /// Circle radius, m.
    #[serde(default)]
    pub radius: Option<f64>,
    /// Hz: a scalar for the circle, one per joint for joint sines.
    #[serde(default)]
    pub frequency_hz: Option<PerAxis>,
    /// Joint sines: rad per joint.
    #[serde(default)]
    pub offset: Option<PerAxis>,
    #[serde(default)]
    pub amplitude: Option<PerAxis>,
    #[serde(default)]
    pub phase_rad: Option<PerAxis>,
    /// Minimum jerk: start and goal in the controller's space, start time and duration.
    #[serde(default)]
    pub start: Option<Vec<f64>>,
    #[serde(default)]
    pub goal: Option<Vec<f64>>,
    #[serde(default)]
    pub start_s: Option<f64>,
    #[serde(default)]
    pub duration_s: Option<f64>,
}

/// How the reference begins at the first state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartKind {
    /// From the measured position and velocity, the generator approaches the trajectory's
    /// start (its position, velocity and acceleration) within the limits; the trajectory's
    /// clock starts when the approach ends. The reference never jumps.
    #[default]
    Approach,
    /// The trajectory from t = 0 wherever the arm is: the paper's experiment (a step of the
    /// reference at the first tick).
    Step,
}

/// The online motion generator (Ruckig) every reference comes out of: per-axis limits in the
/// controller's space (m, m/s, ... in task space; rad, rad/s, ... in joint space).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    #[serde(default)]
    pub start: StartKind,
    pub max_velocity: PerAxis,
    pub max_acceleration: PerAxis,
    pub max_jerk: PerAxis,
    /// A motion is done when its generator has finished and the tracking error is below
    /// this (m or rad).
    #[serde(default = "default_done_tolerance")]
    pub tolerance: f64,
}

fn default_done_tolerance() -> f64 {
    1e-3
}

/// The most waypoints one command carries.
pub const MAX_WAYPOINTS: usize = 16;
/// The most commands a script holds.
pub const MAX_SCRIPT: usize = 64;
/// The most commands the controller's loop takes in one tick.
pub const MAX_COMMANDS_PER_TICK: usize = 8;

/// What a script entry does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScriptKind {
    /// Move to `joints` or `task`, at rest.
    Move,
    /// Through `joint_points` or `task_points` in turn, at rest at each.
    Waypoints,
    /// Decelerate within the limits and stay.
    Hold,
    /// The cell's `[trajectory]`, approached from where the arm is.
    Trajectory,
}

/// One scripted command: `at_s` into the run, as if a client had sent it then.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptCommand {
    pub at_s: f64,
    pub kind: ScriptKind,
    /// A joint-space target, rad (move).
    #[serde(default)]
    pub joints: Option<Vec<f64>>,
    /// A task-space target, m (move).
    #[serde(default)]
    pub task: Option<Vec<f64>>,
    /// Joint-space waypoints (waypoints).
    #[serde(default)]
    pub joint_points: Option<Vec<Vec<f64>>>,
    /// Task-space waypoints (waypoints).
    #[serde(default)]
    pub task_points: Option<Vec<Vec<f64>>>,
    /// Fractions (0, 1] of `[motion]`'s velocity and acceleration (and jerk) limits.
    #[serde(default)]
    pub velocity_scaling: Option<f64>,
    #[serde(default)]
    pub acceleration_scaling: Option<f64>,
}

/// Clients of a running cell.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandsConfig {
    /// A client that holds control and sends nothing (no command, no keep-alive) for this
    /// long loses it, and the cell holds (lockstep: at least `plant.lockstep_timeout_s`).
    #[serde(default = "default_client_timeout")]
    pub client_timeout_ms: f64,
    /// The members of this group (and the cell's own user) may command the cell through its
    /// Unix socket in `socket_dir`; absent: no socket, only the cell's own user (over
    /// iceoryx2) commands it.
    #[serde(default)]
    pub group: Option<String>,
    /// Where the cell's command socket lives (`<socket_dir>/<namespace>.sock`).
    #[serde(default = "default_socket_dir")]
    pub socket_dir: String,
    /// Clients that may be connected at once (iceoryx2 and socket clients each).
    #[serde(default = "default_max_clients")]
    pub max_clients: u32,
    /// A servo target older than this when it reaches the loop is dropped (counted); a
    /// stream that stops goes on as its last target did for this long, then stops.
    #[serde(default = "default_servo_max_age")]
    pub servo_max_age_ms: f64,
    /// The reference meets each servo target's path this far ahead of the target: longer
    /// is smoother (a disagreement between targets is corrected over it), shorter follows
    /// a path that turns suddenly sooner.
    #[serde(default = "default_servo_lookahead")]
    pub servo_lookahead_ms: f64,
    /// Commands played at their time (`nerve run` and `nerve sim`).
    #[serde(default)]
    pub script: Vec<ScriptCommand>,
}

impl Default for CommandsConfig {
    fn default() -> Self {
        Self {
            client_timeout_ms: default_client_timeout(),
            group: None,
            socket_dir: default_socket_dir(),
            max_clients: default_max_clients(),
            servo_max_age_ms: default_servo_max_age(),
            servo_lookahead_ms: default_servo_lookahead(),
            script: Vec::new(),
        }
    }
}

fn default_client_timeout() -> f64 {
    100.0
}
fn default_socket_dir() -> String {
    "/run/nerve".into()
}
fn default_max_clients() -> u32 {
    8
}
fn default_servo_max_age() -> f64 {
    50.0
}
fn default_servo_lookahead() -> f64 {
    50.0
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoopMode {
    /// The plant follows the clock.
    #[default]
    Realtime,
    /// The plant advances as soon as it has the torque and the verdict of a tick.
    Lockstep,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WaitKind {
    /// Poll, sleeping `poll_us` between polls.
    Sleep,
    /// Busy-poll (needs a core of its own).
    Spin,
    /// Block on an iceoryx2 event the peer notifies.
    Event,
}

/// How one process waits and where it runs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessLoopConfig {
    pub wait: WaitKind,
    /// Poll interval of `wait = "sleep"`, microseconds.
    #[serde(default = "default_poll_us")]
    pub poll_us: f64,
    /// SCHED_FIFO priority 1..=99 (absent: normal scheduling).
    #[serde(default)]
    pub priority: Option<u8>,
    /// CPU to pin the process's loop thread to.
    #[serde(default)]
    pub cpu: Option<usize>,
}

fn default_poll_us() -> f64 {
    20.0
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Run length, s; absent or `"until_stopped"`: the run goes on until it is stopped
    /// (SIGTERM, `systemctl stop`). Offline runs need a length.
    #[serde(default, deserialize_with = "duration_or_until_stopped")]
    pub duration_s: Option<f64>,
    #[serde(default)]
    pub mode: LoopMode,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) in every process.
    #[serde(default = "default_true")]
    pub lock_memory: bool,
    /// Hold /dev/cpu_dma_latency at 0 while running.
    #[serde(default = "default_true")]
    pub dma_latency: bool,
    /// Refuse to start when any requested real-time setting cannot be applied.
    #[serde(default)]
    pub require_rt: bool,
    /// How long a process waits for its peers at start, s.
    #[serde(default = "default_start_timeout")]
    pub start_timeout_s: f64,
    #[serde(default = "default_plant_loop")]
    pub plant: ProcessLoopConfig,
    #[serde(default = "default_controller_loop")]
    pub controller: ProcessLoopConfig,
    #[serde(default = "default_supervisor_loop")]
    pub supervisor: ProcessLoopConfig,
}

fn default_true() -> bool {
    true
}
fn default_start_timeout() -> f64 {
    30.0
}
// Defaults for 2 cores: nobody spins, the controller (the latency path) blocks on an event,
// the plant polls for the torque, the supervisor polls coarsely; the plant has the highest
// priority because it is the clock.
fn default_plant_loop() -> ProcessLoopConfig {
    ProcessLoopConfig {
        wait: WaitKind::Sleep,
        poll_us: 20.0,
        priority: Some(80),
        cpu: None,
    }
}
fn default_controller_loop() -> ProcessLoopConfig {
    ProcessLoopConfig {
        wait: WaitKind::Event,
        poll_us: 20.0,
        priority: Some(79),
        cpu: None,
    }
}
fn default_supervisor_loop() -> ProcessLoopConfig {
    ProcessLoopConfig {
        wait: WaitKind::Sleep,
        poll_us: 200.0,
        priority: Some(70),
        cpu: None,
    }
}

impl LoopConfig {
    /// Control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Ticks in a run: t_k = k T for k in 0..cycles; `None` for a run until stopped.
    pub fn cycles(&self) -> Option<u64> {
        self.duration_s.map(|d| (d * self.rate_hz).round() as u64)
    }

    /// The time the second half of a run starts, s: where the second-half metrics begin
    /// (never, for a run until stopped).
    pub fn second_half_s(&self) -> f64 {
        self.duration_s.map_or(f64::INFINITY, |d| 0.5 * d)
    }
}

/// `duration_s = 10.0`, or `duration_s = "until_stopped"` (the same as leaving it out).
fn duration_or_until_stopped<'de, D: serde::Deserializer<'de>>(
    de: D,
) -> Result<Option<f64>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Length {
        Seconds(f64),
        Words(String),
    }
    match Length::deserialize(de)? {
        Length::Seconds(s) => Ok(Some(s)),
        Length::Words(w) if w == "until_stopped" => Ok(None),
        Length::Words(w) => Err(serde::de::Error::custom(format!(
            "expected a number of seconds or \"until_stopped\", got {w:?}"
        ))),
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Where run directories go when `--out` is not given.
    #[serde(default = "default_runs_dir")]
    pub dir: String,
    /// The error below which tracking counts as settled (m or rad).
    #[serde(default = "default_settle_tolerance")]
    pub settle_tolerance: f64,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            dir: default_runs_dir(),
            settle_tolerance: default_settle_tolerance(),
        }
    }
}

fn default_runs_dir() -> String {
    "runs".into()
}

fn default_settle_tolerance() -> f64 {
    1e-3
}

/// Bounds the supervisor enforces, all after `grace_s` and only after `debounce_cycles`
/// consecutive violations. The real-time plant refuses a cell without the tracking-error,
/// joint-position and joint-velocity bounds; `max_torque` is optional.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// |e| bound: metres in task space, radians in joint space.
    #[serde(default)]
    pub max_tracking_error: Option<f64>,
    /// |q_i| bound per joint, rad.
    #[serde(default)]
    pub max_joint_position: Option<PerAxis>,
    /// |dq_i| bound per joint, rad/s.
    #[serde(default)]
    pub max_joint_velocity: Option<PerAxis>,
    /// |tau_i| bound per joint (applied torque), N m.
    #[serde(default)]
    pub max_torque: Option<PerAxis>,
    /// A safe stop (`torque_saturated`) when the applied torque has been at
    /// `robot.torque_limit` on some joint for this long in a row, s: a loop that only
    /// bangs between its limits has failed, inside the error bound or not.
    #[serde(default = "default_max_saturated")]
    pub max_saturated_s: f64,
    #[serde(default = "default_grace")]
    pub grace_s: f64,
    #[serde(default = "default_debounce")]
    pub debounce_cycles: u32,
    /// The plant safe-stops when the newest verdict it has is for a tick this long ago
    /// (counted in ticks at the cell's rate, so a stall of the plant itself does not count).
    #[serde(default = "default_heartbeat_timeout")]
    pub heartbeat_timeout_ms: f64,
    /// Once the run is going, the supervisor and the controller conclude that the plant is
    /// gone when no state came for this long (lockstep: at least `plant.lockstep_timeout_s`).
    #[serde(default = "default_plant_timeout")]
    pub plant_timeout_ms: f64,
    /// Interval of the HdrHistogram interval logs, s.
    #[serde(default = "default_histogram_interval")]
    pub histogram_interval_s: f64,
    /// Run time the flight recorder keeps (the samples of the last this many seconds of
    /// ticks), s.
    #[serde(default = "default_flight_recorder")]
    pub flight_recorder_s: f64,
    /// The recording keeps every state and torque, and one telemetry sample (the
    /// controller's estimates, for the plots) in every block of n ticks: the first the
    /// controller published in it (1: every one).
    #[serde(default = "default_telemetry_every")]
    pub record_telemetry_every: u32,
    /// A new recording segment (and interval logs) every this much run time, s; the one
    /// being written is recording.mcap, the finished ones recording-NNNN.mcap.
    #[serde(default = "default_rotate")]
    pub recording_rotate_s: f64,
    /// Finished segments kept; older ones are deleted, so a service's run directory stays
    /// bounded (about keep + 1 segments).
    #[serde(default = "default_keep")]
    pub recording_keep: u32,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            max_tracking_error: None,
            max_joint_position: None,
            max_joint_velocity: None,
            max_torque: None,
            max_saturated_s: default_max_saturated(),
            grace_s: default_grace(),
            debounce_cycles: default_debounce(),
            heartbeat_timeout_ms: default_heartbeat_timeout(),
            plant_timeout_ms: default_plant_timeout(),
            histogram_interval_s: default_histogram_interval(),
            flight_recorder_s: default_flight_recorder(),
            record_telemetry_every: default_telemetry_every(),
            recording_rotate_s: default_rotate(),
            recording_keep: default_keep(),
        }
    }
}

fn default_grace() -> f64 {
    0.0
}
fn default_max_saturated() -> f64 {
    0.5
}
fn default_debounce() -> u32 {
    3
}
fn default_heartbeat_timeout() -> f64 {
    100.0
}
// Long enough for this VM's 10-50 ms stalls, short enough that a dead plant is noticed at once.
fn default_plant_timeout() -> f64 {
    250.0
}
fn default_histogram_interval() -> f64 {
    1.0
}
fn default_flight_recorder() -> f64 {
    2.0
}
fn default_telemetry_every() -> u32 {
    10
}
fn default_rotate() -> f64 {
    600.0
}
fn default_keep() -> u32 {
    6
}

#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Services live under `nerve/<namespace>/`; default: the cell's name.
    #[serde(default)]
    pub namespace: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsConfig {
    /// The controller sends a NaN torque at the first tick at or after this time, s.
    #[serde(default)]
    pub nan_torque_at_s: Option<f64>,
    /// The controller stops answering from this time on, s.
    #[serde(default)]
    pub controller_silent_at_s: Option<f64>,
    /// The plant's loop thread hangs at this time (until the process is stopped), s: what a
    /// systemd watchdog is for.
    #[serde(default)]
    pub loop_stall_at_s: Option<f64>,
}

/// The hold law's default braking time constant, s.
pub const DEFAULT_MISS_DAMPING_S: f64 = 0.05;

impl CellConfig {
    /// The periods of actuation delay a torque meets: the simulator's
    /// `actuation_delay_cycles`, and at least one (drives apply a torque at the next SYNC;
    /// assumed of any plant, on the safe side).
    pub fn actuation_delay_periods(&self) -> u32 {
        self.sim().actuation_delay_cycles.max(1)
    }

    /// The fastest brake the hold law may have without overshoot, in periods: with d periods
    /// of delay the velocity follows z^(d+1) - z^d + T / Td = 0, whose roots stay real and
    /// positive while T / Td <= d^d / (d + 1)^(d + 1) (4 periods for d = 1, 6.75 for 2).
    pub fn min_miss_damping_periods(&self) -> f64 {
        let d = f64::from(self.actuation_delay_periods());
        (d + 1.0).powf(d + 1.0) / d.powf(d)
    }

    /// `plant.miss_damping_s`, or its default: 50 ms, or the fewest periods the delay allows
    /// where that is longer (a slow cell).
    pub fn miss_damping_s(&self) -> f64 {
        self.plant.miss_damping_s.unwrap_or_else(|| {
            DEFAULT_MISS_DAMPING_S.max(self.min_miss_damping_periods() / self.timing.rate_hz)
        })
    }

    /// The simulator's settings: `[plant.sim]`, or its defaults when the section is absent.
    pub fn sim(&self) -> &SimConfig {
        static DEFAULT: std::sync::LazyLock<SimConfig> =
            std::sync::LazyLock::new(SimConfig::default);
        self.plant.sim.as_ref().unwrap_or(&DEFAULT)
    }

    /// A fingerprint of what the processes of a cell must agree on to run together: joints,
    /// rate, the controller's space and the loop mode (FNV-1a over their canonical text, so
    /// it is the same in every build). Peers with different fingerprints refuse each other.
    pub fn loop_fingerprint(&self) -> u64 {
        let text = format!(
            "joints={};rate_hz={:?};space={};dim={};mode={}",
            self.joints(),
            self.timing.rate_hz,
            self.controller.space,
            self.space_dim(),
            self.timing.mode
        );
        text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    /// The IPC namespace: `[ipc] namespace` or the cell's name.
    pub fn namespace(&self) -> String {
        self.ipc
            .namespace
            .clone()
            .unwrap_or_else(|| self.name.clone())
    }

    /// Number of joints of the robot.
    pub fn joints(&self) -> usize {
        match &self.robot.arm {
            Some(arm) => arm.joints.len(),
            None => self.robot.mass.len(),
        }
    }

    /// Dimension of the tip's position: 3 for a URDF arm, 2 for a planar one.
    pub fn task_dim(&self) -> usize {
        if self.robot.model == RobotModel::Urdf {
            3
        } else {
            2
        }
    }

    /// Dimension of the controller's space: 2 in task space, the joint count in joint space.
    pub fn space_dim(&self) -> usize {
        match self.controller.space {
            Space::Task => 2,
            Space::Joint => self.joints(),
        }
    }
}
