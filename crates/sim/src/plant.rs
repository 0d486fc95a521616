//! The simulated plant: the true robot integrated with fixed-step RK4 under a zero-order-hold
//! torque, plus the scenario (friction, disturbance torques, payload changes) and the
//! actuation delay of the drives it stands in for.
//!
//! Per control period T the applied torque is held constant and the state is advanced in
//! `substeps` RK4 steps of T / substeps. Disturbances are functions of continuous time, so
//! the integrator sees them inside the period; payload changes are discrete and take effect
//! at the first tick at or after their time (shared/MODEL.md's discretisation). With an
//! actuation delay of d periods, the torque commanded at t_k acts over [t_k+d, t_k+d+1], as a
//! drive in cyclic synchronous mode applies its target at the next SYNC (shared/CAN.md).

use nalgebra::{DMatrix, DVector};
use nerve_config::{CellConfig, DisturbanceKind};
use nerve_model::{Manipulator, Robot, cholesky_solve_in_place};

/// Why the plant cannot go on.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantError {
    /// The integrated state became non-finite (the arm was driven unstable).
    NonFiniteState { t_s: f64 },
    /// The inertia matrix lost positive definiteness (non-physical parameters).
    SingularInertia { t_s: f64 },
}

impl std::fmt::Display for PlantError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlantError::NonFiniteState { t_s } => {
                write!(
                    f,
                    "the simulated state became non-finite at t = {t_s:.4} s (the loop went unstable)"
                )
            }
            PlantError::SingularInertia { t_s } => {
                write!(
                    f,
                    "the inertia matrix is not positive definite at t = {t_s:.4} s"
                )
            }
        }
    }
}

impl std::error::Error for PlantError {}

/// An external torque on one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Disturbance {
    Constant {
        joint: usize,
        value: f64,
    },
    Step {
        joint: usize,
        at_s: f64,
        value: f64,
    },
    Sine {
        joint: usize,
        amplitude: f64,
        omega: f64,
        phase: f64,
    },
}

impl Disturbance {
    fn add_to(&self, t: f64, tau: &mut DVector<f64>) {
        match *self {
            Disturbance::Constant { joint, value } => tau[joint] += value,
            Disturbance::Step { joint, at_s, value } => {
                if t >= at_s {
                    tau[joint] += value
                }
            }
            Disturbance::Sine {
                joint,
                amplitude,
                omega,
                phase,
            } => tau[joint] += amplitude * (omega * t + phase).sin(),
        }
    }
}

/// A link mass change at a time (0-based link).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayloadChange {
    pub at_s: f64,
    pub link: usize,
    pub mass: f64,
}

/// The cell's payload changes in time order, applied to a robot as time passes: what the
/// simulator does, and what rebuilding a run's true model from its recording does.
#[derive(Debug, Clone, Default)]
pub struct PayloadSchedule {
    changes: Vec<PayloadChange>,
    next: usize,
}

impl PayloadSchedule {
    pub fn from_config(cell: &CellConfig) -> Self {
        let mut changes: Vec<_> = cell
            .sim()
            .payload
            .iter()
            .map(|c| PayloadChange {
                at_s: c.at_s,
                link: c.link - 1,
                mass: c.mass,
            })
            .collect();
        changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Self { changes, next: 0 }
    }

    /// Applies to `robot` every change due by `t_s` not applied yet.
    pub fn apply_due(&mut self, t_s: f64, robot: &mut Robot) {
        while let Some(change) = self.changes.get(self.next) {
            if change.at_s > t_s {
                break;
            }
            robot.set_link_mass(change.link, change.mass);
            self.next += 1;
        }
    }
}

/// The torques commanded but not yet acting: a ring of d periods, allocated once.
#[derive(Debug, Clone)]
struct DelayLine {
    slots: Vec<DVector<f64>>,
    next: usize,
}

impl DelayLine {
    fn new(periods: usize, joints: usize) -> Self {
        Self {
            slots: vec![DVector::zeros(joints); periods],
            next: 0,
        }
    }

    /// The torque that acts over the coming period if `commanded` is sent now.
    fn due<'a>(&'a self, commanded: &'a DVector<f64>) -> &'a DVector<f64> {
        self.slots.get(self.next).unwrap_or(commanded)
    }

    /// Sends `commanded`; writes the torque acting over the coming period into `acting`.
    fn push(&mut self, commanded: &DVector<f64>, acting: &mut DVector<f64>) {
        match self.slots.get_mut(self.next) {
            None => acting.copy_from(commanded),
            Some(slot) => {
                acting.copy_from(slot);
                slot.copy_from(commanded);
                self.next = (self.next + 1) % self.slots.len();
            }
        }
    }
}

#[derive(Debug, Clone)]
pub struct SimPlant {
    robot: Robot,
    q: DVector<f64>,
    dq: DVector<f64>,
    tick: u64,
    rate_hz: f64,
    substeps: u32,
    viscous: Vec<f64>,
    coulomb: Vec<f64>,
    disturbances: Vec<Disturbance>,
    payloads: PayloadSchedule,
    delay: DelayLine,
    /// The torque that acted over the last period.
    applied: DVector<f64>,
    scratch: Rk4Scratch,
}

#[derive(Debug, Clone)]
struct Rk4Scratch {
    kq: [DVector<f64>; 4],
    kdq: [DVector<f64>; 4],
    q: DVector<f64>,
    dq: DVector<f64>,
    m: DMatrix<f64>,
    h: DVector<f64>,
    /// The net joint torque of a stage (command, disturbances, friction).
    net: DVector<f64>,
}

impl SimPlant {
    /// The plant of a validated cell config, at its initial state (t = 0).
    pub fn from_config(cell: &CellConfig) -> Self {
        let n = cell.joints();
        let sim = cell.sim();
        let friction =
            |pick: fn(&nerve_config::FrictionConfig) -> &Option<nerve_config::PerAxis>| {
                sim.friction
                    .as_ref()
                    .and_then(|f| pick(f).as_ref())
                    .map(|v| v.resolve(n))
                    .unwrap_or_else(|| vec![0.0; n])
            };
        let disturbances = sim
            .disturbance
            .iter()
            .map(|d| {
                let joint = d.joint - 1;
                match d.kind {
                    DisturbanceKind::Constant => Disturbance::Constant {
                        joint,
                        value: d.value.unwrap_or(0.0),
                    },
                    DisturbanceKind::Step => Disturbance::Step {
                        joint,
                        at_s: d.at_s.unwrap_or(0.0),
                        value: d.value.unwrap_or(0.0),
                    },
                    DisturbanceKind::Sine => Disturbance::Sine {
                        joint,
                        amplitude: d.amplitude.unwrap_or(0.0),
                        omega: d.omega_rad_s.unwrap_or(0.0),
                        phase: d.phase_rad.unwrap_or(0.0),
                    },
                }
            })
            .collect();
        let q0 = DVector::from_column_slice(&cell.robot.q0);
        let dq0 = cell
            .robot
            .dq0
            .as_deref()
            .map(DVector::from_column_slice)
            .unwrap_or_else(|| DVector::zeros(n));
        let mut plant = Self::new(
            cell.plant_robot(),
            q0,
            dq0,
            cell.timing.rate_hz,
            sim.substeps,
        );
        plant.viscous = friction(|f| &f.viscous);
        plant.coulomb = friction(|f| &f.coulomb);
        plant.disturbances = disturbances;
        plant.payloads = PayloadSchedule::from_config(cell);
        plant.delay = DelayLine::new(sim.actuation_delay_cycles as usize, n);
        plant.apply_due_payloads();
        plant
    }

    /// A frictionless, undisturbed plant of `robot` starting at (q0, dq0).
    pub fn new(
        robot: Robot,
        q0: DVector<f64>,
        dq0: DVector<f64>,
        rate_hz: f64,
        substeps: u32,
    ) -> Self {
        let n = robot.dof();
        let v = || DVector::zeros(n);
        Self {
            robot,
            q: q0,
            dq: dq0,
            tick: 0,
            rate_hz,
            substeps,
            viscous: vec![0.0; n],
            coulomb: vec![0.0; n],
            disturbances: Vec::new(),
            payloads: PayloadSchedule::default(),
            delay: DelayLine::new(0, n),
            applied: v(),
            scratch: Rk4Scratch {
                kq: [v(), v(), v(), v()],
                kdq: [v(), v(), v(), v()],
                q: v(),
                dq: v(),
                m: DMatrix::zeros(n, n),
                h: v(),
                net: v(),
            },
        }
    }

    /// The true robot, with every payload change due so far applied.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Current tick k; the plant is at t_k = k / rate.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn time_s(&self) -> f64 {
        self.tick as f64 / self.rate_hz
    }

    /// One period of braking: every joint's rate moves towards zero by at most
    /// `deceleration * T` (a brake's saturated torque), the angle follows the trapezoid of the
    /// rates. The torque that produces this motion (inverse dynamics) becomes
    /// [`applied`](Self::applied). Returns true once every joint stands.
    pub fn brake_step(&mut self, deceleration: f64) -> bool {
        let tau = &mut self.applied;
        let period = 1.0 / self.rate_hz;
        let step = deceleration * period;
        let s = &mut self.scratch;
        for i in 0..self.q.len() {
            let new_dq = self.dq[i] - self.dq[i].clamp(-step, step);
            s.kq[0][i] = (new_dq - self.dq[i]) / period;
            self.q[i] += 0.5 * (self.dq[i] + new_dq) * period;
            s.dq[i] = new_dq;
        }
        self.robot.mass_matrix(&self.q, &mut s.m);
        self.robot.bias(&self.q, &s.dq, &mut s.h);
        s.m.mul_to(&s.kq[0], tau);
        *tau += &s.h;
        self.dq.copy_from(&s.dq);
        self.tick += 1;
        self.apply_due_payloads();
        self.dq.iter().all(|v| *v == 0.0)
    }

    /// One period with the joints locked (a brake holding them): the arm does not move and
    /// the motors apply nothing.
    pub fn hold(&mut self) {
        self.dq.fill(0.0);
        self.applied.fill(0.0);
        self.tick += 1;
        self.apply_due_payloads();
    }

    fn apply_due_payloads(&mut self) {
        let now = self.time_s();
        self.payloads.apply_due(now, &mut self.robot);
    }

    /// The torque that will act over the coming period when `commanded` is sent now: the
    /// command itself, or with an actuation delay the one sent d periods ago.
    pub fn due_torque<'a>(&'a self, commanded: &'a DVector<f64>) -> &'a DVector<f64> {
        self.delay.due(commanded)
    }

    /// The torque that acted over the last period (after the delay; the brake's while
    /// braking).
    pub fn applied(&self) -> &DVector<f64> {
        &self.applied
    }

    /// ddq = M^-1 (tau + d(t) - friction(dq) - C dq - G) at (t, q, dq), into `ddq`; the
    /// joints of `locked` (bit i for joint i) held: their ddq is 0, the others move under
    /// the reduced system M_ff ddq_f = (tau - h)_f (the brakes take whatever torque the
    /// locked joints need). A spatial arm by the articulated-body algorithm, the planar
    /// models by M, h and a Cholesky solve.
    #[allow(clippy::too_many_arguments)]
    fn acceleration(
        locked: u64,
        robot: &Robot,
        viscous: &[f64],
        coulomb: &[f64],
        disturbances: &[Disturbance],
        m: &mut DMatrix<f64>,
        h: &mut DVector<f64>,
        net: &mut DVector<f64>,
        t: f64,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
        ddq: &mut DVector<f64>,
    ) -> bool {
        let coulomb_sign = |v: f64| {
            if v > 0.0 {
                1.0
            } else if v < 0.0 {
                -1.0
            } else {
                0.0
            }
        };
        if let Robot::Spatial(arm) = robot {
            // O(n) and one kinematic pass: the articulated-body algorithm, on the command
            // and the disturbances less friction.
            net.copy_from(tau);
            for d in disturbances {
                d.add_to(t, net);
            }
            for i in 0..net.len() {
                net[i] -= viscous[i] * dq[i] + coulomb[i] * coulomb_sign(dq[i]);
            }
            return arm.articulated_body(q, dq, net, locked, ddq);
        }
        // The planar models: M and h, and a Cholesky solve.
        robot.mass_matrix(q, m);
        robot.bias(q, dq, h);
        ddq.copy_from(tau);
        for d in disturbances {
            d.add_to(t, ddq);
        }
        for i in 0..ddq.len() {
            ddq[i] -= h[i] + viscous[i] * dq[i] + coulomb[i] * coulomb_sign(dq[i]);
        }
        for i in (0..ddq.len()).filter(|i| locked >> i & 1 == 1) {
            m.row_mut(i).fill(0.0);
            m.column_mut(i).fill(0.0);
            m[(i, i)] = 1.0;
            ddq[i] = 0.0;
        }
        cholesky_solve_in_place(m, ddq).is_ok()
    }
}

impl SimPlant {
    pub fn joints(&self) -> usize {
        self.robot.dof()
    }

    /// Joint angles and rates at the current tick.
    pub fn state(&self) -> (&DVector<f64>, &DVector<f64>) {
        (&self.q, &self.dq)
    }

    /// Sends `commanded` and advances one period under the torque that acts now (see
    /// [`due_torque`](Self::due_torque)), held constant over the period.
    pub fn step(&mut self, commanded: &DVector<f64>) -> Result<(), PlantError> {
        self.step_with_locked(commanded, 0)
    }

    /// [`step`](Self::step) with the joints of `locked` (bit i for joint i, at most 64)
    /// held by their brakes over the period: they stand, and the others move under the
    /// torque that acts and gravity (a joint whose brake does not hold, say, beside joints
    /// whose brakes do).
    pub fn step_with_locked(
        &mut self,
        commanded: &DVector<f64>,
        locked: u64,
    ) -> Result<(), PlantError> {
        for i in (0..self.dq.len()).filter(|i| locked >> i & 1 == 1) {
            self.dq[i] = 0.0;
        }
        self.delay.push(commanded, &mut self.applied);
        let t0 = self.time_s();
        let h = 1.0 / (self.rate_hz * self.substeps as f64);
        let Self {
            robot,
            q,
            dq,
            viscous,
            coulomb,
            disturbances,
            applied: tau,
            scratch: s,
            ..
        } = self;
        let tau = &*tau;
        for sub in 0..self.substeps {
            let t = t0 + sub as f64 * h;
            // Stage i evaluates at (t + c_i h, y + a_i h k_{i-1}) with c = a = (0, 1/2, 1/2, 1).
            for stage in 0..4 {
                let (c, weight) = match stage {
                    0 => (0.0, 0.0),
                    1 | 2 => (0.5, 0.5),
                    _ => (1.0, 1.0),
                };
                if stage == 0 {
                    s.q.copy_from(q);
                    s.dq.copy_from(dq);
                } else {
                    for i in 0..q.len() {
                        s.q[i] = q[i] + weight * h * s.kq[stage - 1][i];
                        s.dq[i] = dq[i] + weight * h * s.kdq[stage - 1][i];
                    }
                }
                s.kq[stage].copy_from(&s.dq);
                let ok = Self::acceleration(
                    locked,
                    robot,
                    viscous,
                    coulomb,
                    disturbances,
                    &mut s.m,
                    &mut s.h,
                    &mut s.net,
                    t + c * h,
                    &s.q,
                    &s.dq,
                    tau,
                    &mut s.kdq[stage],
                );
                if !ok {
                    let finite = s.q.iter().chain(s.dq.iter()).all(|v| v.is_finite());
                    return Err(if finite {
                        PlantError::SingularInertia { t_s: t }
                    } else {
                        PlantError::NonFiniteState { t_s: t }
                    });
                }
            }
            for i in 0..q.len() {
                q[i] += h / 6.0 * (s.kq[0][i] + 2.0 * s.kq[1][i] + 2.0 * s.kq[2][i] + s.kq[3][i]);
                dq[i] +=
                    h / 6.0 * (s.kdq[0][i] + 2.0 * s.kdq[1][i] + 2.0 * s.kdq[2][i] + s.kdq[3][i]);
            }
        }
        self.tick += 1;
        if self.q.iter().chain(self.dq.iter()).any(|v| !v.is_finite()) {
            return Err(PlantError::NonFiniteState { t_s: self.time_s() });
        }
        self.apply_due_payloads();
        Ok(())
    }
}
