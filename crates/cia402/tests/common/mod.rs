//! A cell in one thread, on simulated time: a master and simulated drives on an in-process
//! bus, each drive moving a joint of unit-free toy dynamics (inertia, a braking ramp) one
//! period per SYNC, as `nerve drive-sim` moves the arm.

#![allow(dead_code)]

use std::time::Duration;

use nerve_can::{CanBus, Frame, InProcessBus, InProcessEndpoint};
use nerve_cia402::{
    Actuation, BusSink, CycleFault, DelayLine, Direction, DriveConfig, DriveParams, FrameSink,
    JointGeometry, JointMeasurement, JointState, Master, MasterParams, NodeId, SimDrive,
    StartError, StartProgress,
};

pub const PERIOD: Duration = Duration::from_millis(1);
/// Joint inertia, kg m^2, and the brake's deceleration, rad/s^2.
pub const INERTIA: f64 = 0.5;
pub const BRAKE: f64 = 20.0;
pub const RATED_TORQUE_MNM: u32 = 2500;

pub fn node(id: u8) -> NodeId {
    NodeId::new(id).unwrap()
}

pub fn geometry() -> JointGeometry {
    JointGeometry {
        gear_ratio: 100.0,
        increments_per_rev: 1 << 17,
        direction: Direction::Positive,
        offset_rad: 0.0,
    }
}

pub fn drive_params(id: u8) -> DriveParams {
    DriveParams {
        node: node(id),
        geometry: geometry(),
        expected_rated_torque_mnm: Some(RATED_TORQUE_MNM),
        torque_limit_nm: Some(300.0),
        quick_stop_option: Some(6),
        fault_reaction_option: Some(2),
        quick_stop_deceleration_rad_s2: Some(BRAKE),
        identity: Default::default(),
        eds: None,
    }
}

pub fn master_params(ids: &[u8]) -> MasterParams {
    MasterParams::new(
        node(127),
        PERIOD,
        ids.iter().map(|&i| drive_params(i)).collect(),
    )
}

pub fn drive_config(id: u8) -> DriveConfig {
    DriveConfig::new(node(id), geometry(), RATED_TORQUE_MNM)
}

/// One joint of the toy arm.
#[derive(Debug, Clone, Copy, Default)]
pub struct Joint {
    pub position: f64,
    pub velocity: f64,
    pub applied: f64,
}

impl Joint {
    /// One period under `actuation`.
    pub fn step(&mut self, actuation: Actuation, dt: f64) {
        match actuation {
            Actuation::Torque(t) => {
                self.velocity += t / INERTIA * dt;
                self.applied = t;
            }
            Actuation::Brake => {
                let dv = (BRAKE * dt).min(self.velocity.abs());
                self.applied = -self.velocity.signum() * dv / dt * INERTIA;
                self.velocity -= self.velocity.signum() * dv;
            }
            // The toy arm has no gravity: a free joint coasts.
            Actuation::Free => self.applied = 0.0,
        }
        self.position += self.velocity * dt;
    }
}

pub struct Node {
    pub bus: InProcessEndpoint,
    pub drive: SimDrive,
    pub joint: Joint,
}

pub struct Cell {
    pub now_ns: u64,
    pub bus: InProcessBus,
    master_bus: InProcessEndpoint,
    pub master: Master,
    pub nodes: Vec<Node>,
    /// Frames for which this returns true never reach the master (a lost frame).
    pub drop_to_master: fn(&Frame) -> bool,
    /// Whether the master takes part (false: as if its process were gone).
    pub master_alive: bool,
    /// The master's RPDOs find the transmit queue full (ENOBUFS): refused, never sent.
    pub rpdos_refused: bool,
    /// A drive (by index) whose every frame is held back by the line's delay, as a slow
    /// drive answers; its TPDOs beyond its synchronous window (0x1007) discarded.
    pub late: Option<(usize, DelayLine)>,
    /// Whether the late drive honours its synchronous window (false: one without 0x1007).
    pub late_honours_window: bool,
}

/// A transmit queue that is full: every frame refused.
pub struct FullQueue;

impl FrameSink for FullQueue {
    fn send(&mut self, _: Frame) -> bool {
        false
    }
}

fn keep(_: &Frame) -> bool {
    false
}

impl Cell {
    pub fn new(params: MasterParams, drives: Vec<DriveConfig>) -> Self {
        let bus = InProcessBus::new(256);
        let master_bus = bus.endpoint();
        let mut nodes: Vec<Node> = drives
            .into_iter()
            .map(|config| Node {
                bus: bus.endpoint(),
                drive: SimDrive::new(config).unwrap(),
                joint: Joint::default(),
            })
            .collect();
        for n in &mut nodes {
            n.drive.power_on(0, &mut BusSink::new(&mut n.bus));
        }
        let mut cell = Self {
            now_ns: 0,
            bus,
            master_bus,
            master: Master::new(params).unwrap(),
            nodes,
            drop_to_master: keep,
            master_alive: true,
            rpdos_refused: false,
            late: None,
            late_honours_window: true,
        };
        cell.deliver();
        cell
    }

    pub fn period_ns(&self) -> u64 {
        self.master.params().cycle_period.as_nanos() as u64
    }

    /// Passes frames around until the bus is quiet; a drive seeing SYNC first moves its
    /// joint one period and measures it.
    pub fn deliver(&mut self) {
        let dt = self.period_ns() as f64 * 1e-9;
        let honours = self.late_honours_window;
        loop {
            let mut moved = false;
            for (j, n) in self.nodes.iter_mut().enumerate() {
                let mut late = self.late.as_mut().filter(|(i, _)| *i == j).map(|(_, d)| d);
                if let Some(line) = late.as_mut() {
                    line.flush(self.now_ns, &mut BusSink::new(&mut n.bus));
                }
                while let Some(r) = n.bus.try_receive().unwrap() {
                    if nerve_cia402::codec::is_sync(&r.frame) {
                        n.joint.step(n.drive.actuation(), dt);
                        n.drive.set_measured(JointMeasurement {
                            position_rad: n.joint.position,
                            velocity_rad_s: n.joint.velocity,
                            torque_nm: n.joint.applied,
                        });
                    }
                    let window = n.drive.sync_window_ns().filter(|_| honours);
                    match late.as_mut() {
                        Some(line) => n.drive.on_frame(
                            self.now_ns,
                            &r.frame,
                            line.at(self.now_ns).window(window),
                        ),
                        None => {
                            n.drive
                                .on_frame(self.now_ns, &r.frame, &mut BusSink::new(&mut n.bus))
                        }
                    }
                    moved = true;
                }
                match late {
                    Some(line) => {
                        let window = n.drive.sync_window_ns().filter(|_| honours);
                        n.drive
                            .poll(self.now_ns, line.at(self.now_ns).window(window));
                    }
                    None => n.drive.poll(self.now_ns, &mut BusSink::new(&mut n.bus)),
                }
            }
            while let Some(r) = self.master_bus.try_receive().unwrap() {
                if self.master_alive && !(self.drop_to_master)(&r.frame) {
                    self.master.on_frame(self.now_ns, &r.frame);
                }
                moved = true;
            }
            if !moved {
                return;
            }
        }
    }

    /// One poll of start, the frames it caused, then 100 us of simulated time.
    pub fn start_step(&mut self) -> Result<StartProgress, StartError> {
        let progress = self
            .master
            .poll_start(self.now_ns, &mut BusSink::new(&mut self.master_bus))?;
        self.deliver();
        if progress != StartProgress::Done {
            self.now_ns += 100_000;
        }
        Ok(progress)
    }

    /// Runs start to its end.
    pub fn start(&mut self) -> Result<(), StartError> {
        for _ in 0..100_000 {
            if self.start_step()? == StartProgress::Done {
                return Ok(());
            }
        }
        panic!("start neither finished nor failed");
    }

    /// One cycle: SYNC, TPDOs, state, RPDOs with `torques`; then one period passes.
    pub fn cycle(&mut self, torques: &[f64]) -> Result<JointState, CycleFault> {
        self.cycle_in_place(torques).cloned()
    }

    /// Opens a cycle (SYNC) and passes its frames around, leaving it open.
    pub fn open_cycle(&mut self) {
        let mut sink = BusSink::new(&mut self.master_bus);
        self.master.begin_cycle(self.now_ns, &mut sink).unwrap();
        self.deliver();
    }

    /// [`Cell::cycle`] without copying the state out (allocation-free).
    pub fn cycle_in_place(&mut self, torques: &[f64]) -> Result<&JointState, CycleFault> {
        let mut sink = BusSink::new(&mut self.master_bus);
        self.master.begin_cycle(self.now_ns, &mut sink).unwrap();
        self.deliver();
        let fault = self.master.end_cycle().err();
        if self.rpdos_refused {
            self.master.command(torques, &mut FullQueue).unwrap();
        } else {
            let mut sink = BusSink::new(&mut self.master_bus);
            self.master.command(torques, &mut sink).unwrap();
        }
        self.deliver();
        self.now_ns += self.period_ns();
        match fault {
            Some(f) => Err(f),
            None => Ok(self.master.state()),
        }
    }

    pub fn quick_stop(&mut self) {
        self.master
            .quick_stop(&mut BusSink::new(&mut self.master_bus));
    }

    pub fn disable(&mut self) {
        self.master.disable(&mut BusSink::new(&mut self.master_bus));
    }

    /// Lets `duration` pass with the master doing nothing: the joints move on (a real arm
    /// does not wait for SYNC) and the drives measure them every period.
    pub fn idle(&mut self, duration: Duration) {
        let end = self.now_ns + duration.as_nanos() as u64;
        let dt = self.period_ns() as f64 * 1e-9;
        while self.now_ns < end {
            self.now_ns += self.period_ns();
            self.move_joints(dt);
            self.deliver();
        }
    }

    /// `dt` of every joint under its drive's actuation, and the drives' measurement of it.
    fn move_joints(&mut self, dt: f64) {
        for n in &mut self.nodes {
            n.joint.step(n.drive.actuation(), dt);
            n.drive.set_measured(JointMeasurement {
                position_rad: n.joint.position,
                velocity_rad_s: n.joint.velocity,
                torque_nm: n.joint.applied,
            });
        }
    }

    /// Lets `duration` pass between cycles, the master's [`Master::keep_alive`] called
    /// every quarter period (as the plant does while it waits for its first torque).
    pub fn keep_alive_for(&mut self, duration: Duration) {
        let end = self.now_ns + duration.as_nanos() as u64;
        let step = self.period_ns() / 4;
        let dt = step as f64 * 1e-9;
        while self.now_ns < end {
            self.now_ns += step;
            self.move_joints(dt);
            self.master
                .keep_alive(self.now_ns, &mut BusSink::new(&mut self.master_bus));
            self.deliver();
        }
    }

    /// The master's [`Master::keep_alive`] once, its frames left on the bus.
    pub fn keep_alive_now(&mut self) {
        self.master
            .keep_alive(self.now_ns, &mut BusSink::new(&mut self.master_bus));
    }

    /// Sends a frame onto the bus from a node outside the cell.
    pub fn inject(&mut self, frame: Frame) {
        let mut stranger = self.bus.endpoint();
        stranger.send(&frame).unwrap();
        self.deliver();
    }
}
