//! One tracking controller with four laws behind it, all in the same sliding-variable frame.
//!
//! In the controller's space (task: end-effector position of a two-joint arm; joint: the joint
//! angles), with e = pd - p, dxr = dpd + Lambda e, r = de + Lambda e, ddxr = ddpd + Lambda de:
//!
//! | kind              | tau in the space                                         |
//! |-------------------|----------------------------------------------------------|
//! | `rbf`             | M_hat ddxr + C_hat dxr + G_hat + K r + robust(r), adapts |
//! | `computed_torque` | M_nom ddxr + C_nom dxr + G_nom + K r + robust(r)         |
//! | `pd_gravity`      | G_nom + Kp e + Kd de                                     |
//! | `pd`              | Kp e + Kd de                                             |
//!
//! robust(r) is ks sign(r) or ks sat(r / phi). In task space the joint torque is tau = J^T tau_x
//! (paper eq. 2); J, dJ and the nominal model come from `[robot]` with `[controller.nominal]`
//! applied. All buffers are allocated in [`Controller::from_config`]; [`Controller::step`]
//! never allocates.

use nalgebra::{DMatrix, DVector};
use nerve_config::{
    CellConfig, ControllerKind, InitialGravity, NetworkInputs, Placement, RobustKind, Space,
};
use nerve_model::{MAX_JOINTS, Manipulator, Robot, task_space_dynamics};

use crate::placement::Layout;
use crate::rbf::RbfNetworks;
use crate::trajectory::{Reference, Trajectory};

/// The robust term on r.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Robust {
    None,
    Sign { ks: f64 },
    BoundaryLayer { ks: f64, phi: f64 },
}

impl Robust {
    #[inline]
    pub fn apply(&self, r: f64) -> f64 {
        match *self {
            Robust::None => 0.0,
            // sign(0) = 0: no push when exactly on the surface.
            Robust::Sign { ks } => {
                ks * if r > 0.0 {
                    1.0
                } else if r < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            Robust::BoundaryLayer { ks, phi } => ks * (r / phi).clamp(-1.0, 1.0),
        }
    }
}

/// How much of a run until stopped auto placement looks at, s.
const COVERAGE_HORIZON_S: f64 = 60.0;

/// What the last step computed, for recording and supervision.
#[derive(Debug, Clone)]
pub struct Telemetry {
    /// Position in the controller's space (task: x from the nominal kinematics; joint: q).
    pub p: DVector<f64>,
    pub dp: DVector<f64>,
    /// Reference.
    pub pd: DVector<f64>,
    /// Tracking error e = pd - p and its rate.
    pub e: DVector<f64>,
    pub de: DVector<f64>,
    /// Sliding variable r = de + Lambda e.
    pub r: DVector<f64>,
    /// The model terms the law used (networks, nominal model, or zero): M, C, G in its space.
    pub m_hat: DMatrix<f64>,
    pub c_hat: DMatrix<f64>,
    pub g_hat: DVector<f64>,
    /// Force/torque in the controller's space before the map to joints.
    pub tau_space: DVector<f64>,
    /// Frobenius norms of the M, C, G network weights (zero for the other laws).
    pub weight_norms: [f64; 3],
}

impl Telemetry {
    /// Zeroed telemetry of a space of dimension `dim`.
    pub fn new(dim: usize) -> Self {
        let v = || DVector::zeros(dim);
        Self {
            p: v(),
            dp: v(),
            pd: v(),
            e: v(),
            de: v(),
            r: v(),
            m_hat: DMatrix::zeros(dim, dim),
            c_hat: DMatrix::zeros(dim, dim),
            g_hat: v(),
            tau_space: v(),
            weight_norms: [0.0; 3],
        }
    }
}

/// Scratch buffers of one step.
#[derive(Debug, Clone)]
struct Workspace {
    dpd: DVector<f64>,
    ddpd: DVector<f64>,
    dxr: DVector<f64>,
    ddxr: DVector<f64>,
    /// Network inputs s and z = [s; ds].
    s: Vec<f64>,
    z: Vec<f64>,
    /// Joint-space nominal model and the Jacobians (2 x n; task space only).
    m: DMatrix<f64>,
    c: DMatrix<f64>,
    g: DVector<f64>,
    j: DMatrix<f64>,
    dj: DMatrix<f64>,
    /// The nominal inertia in the controller's space (rbf with inertia bounds only).
    m_space: DMatrix<f64>,
}

#[derive(Debug, Clone)]
pub struct Controller {
    kind: ControllerKind,
    space: Space,
    inputs: NetworkInputs,
    period_s: f64,
    nominal: Robot,
    /// Fit the G network to the nominal gravity at the first state (`initial_gravity`).
    fit_gravity: bool,
    started: bool,
    lambda: Vec<f64>,
    k: Vec<f64>,
    kp: Vec<f64>,
    kd: Vec<f64>,
    /// The robust term of each axis (its own ks).
    robust: Vec<Robust>,
    networks: Option<RbfNetworks>,
    ws: Workspace,
    telemetry: Telemetry,
}

impl Controller {
    /// Builds the controller of a validated cell config; all memory is allocated here.
    pub fn from_config(cell: &CellConfig) -> Self {
        let ctl = &cell.controller;
        let (n, dim) = (cell.joints(), cell.space_dim());
        let gains = |g: &Option<nerve_config::PerAxis>| {
            g.as_ref()
                .map(|g| g.resolve(dim))
                .unwrap_or_else(|| vec![0.0; dim])
        };
        let robust = gains(&ctl.ks)
            .into_iter()
            .map(|ks| match ctl.robust {
                RobustKind::None => Robust::None,
                RobustKind::Sign => Robust::Sign { ks },
                RobustKind::BoundaryLayer => Robust::BoundaryLayer {
                    ks,
                    phi: ctl.phi.unwrap_or(1.0),
                },
            })
            .collect();
        let inputs = ctl
            .rbf
            .as_ref()
            .map(|r| r.inputs)
            .unwrap_or(NetworkInputs::Joint);
        // Task inputs are the 2-D end-effector position; joint inputs are the n joint angles.
        let s_dim = match inputs {
            NetworkInputs::Task => 2,
            NetworkInputs::Joint => n,
        };
        let networks = match (ctl.kind, &ctl.rbf) {
            (ControllerKind::Rbf, Some(rbf)) => {
                let layout = match rbf.placement {
                    Placement::Fixed => Layout::fixed(rbf, s_dim),
                    // Validation allows auto only where the inputs are the reference's space.
                    // A run until stopped: the reference over its first minute (the shipped
                    // trajectories are periodic or end well before).
                    Placement::Auto => Layout::auto(
                        rbf,
                        &Trajectory::from_config(cell)
                            .expect("validated: auto placement needs a trajectory")
                            .coverage(
                                cell.timing.duration_s.unwrap_or(COVERAGE_HORIZON_S),
                                cell.timing.period_s(),
                            ),
                    ),
                };
                Some(RbfNetworks::new(rbf, dim, layout))
            }
            _ => None,
        };
        Self {
            kind: ctl.kind,
            space: ctl.space,
            inputs,
            period_s: cell.timing.period_s(),
            nominal: cell.nominal_robot(),
            fit_gravity: ctl.kind == ControllerKind::Rbf
                && ctl
                    .rbf
                    .as_ref()
                    .is_some_and(|r| r.initial_gravity == InitialGravity::Nominal),
            started: false,
            lambda: gains(&ctl.lambda),
            k: gains(&ctl.k),
            kp: gains(&ctl.kp),
            kd: gains(&ctl.kd),
            robust,
            networks,
            ws: Workspace {
                dpd: DVector::zeros(dim),
                ddpd: DVector::zeros(dim),
                dxr: DVector::zeros(dim),
                ddxr: DVector::zeros(dim),
                s: vec![0.0; s_dim],
                z: vec![0.0; 2 * s_dim],
                m: DMatrix::zeros(n, n),
                c: DMatrix::zeros(n, n),
                g: DVector::zeros(n),
                j: DMatrix::zeros(2, n),
                dj: DMatrix::zeros(2, n),
                m_space: DMatrix::zeros(dim, dim),
            },
            telemetry: Telemetry::new(dim),
        }
    }

    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    pub fn space(&self) -> Space {
        self.space
    }

    /// Number of joints the controller commands.
    pub fn joints(&self) -> usize {
        self.nominal.dof()
    }

    /// Dimension of the controller's space.
    pub fn dim(&self) -> usize {
        self.telemetry.e.len()
    }

    /// The RBF networks (kind = "rbf" only).
    pub fn networks(&self) -> Option<&RbfNetworks> {
        self.networks.as_ref()
    }

    /// What the last step computed.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// Sets the G network's weights so that G_hat at the measured pose is the nominal model's
    /// gravity in the controller's space (the least-norm weights that do it), so an arm
    /// standing under gravity gets its holding torque from the first tick.
    fn fit_gravity_at(&mut self, q: &DVector<f64>, dq: &DVector<f64>) {
        let ws = &mut self.ws;
        let n = q.len();
        self.nominal.gravity(q, &mut ws.g);
        // Fixed buffers: this runs on the loop thread (once, at the first state).
        let (mut x, mut g) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        let dim = match self.space {
            Space::Joint => {
                x[..n].copy_from_slice(q.as_slice());
                g[..n].copy_from_slice(ws.g.as_slice());
                n
            }
            Space::Task => {
                self.nominal.mass_matrix(q, &mut ws.m);
                self.nominal.coriolis_matrix(q, dq, &mut ws.c);
                self.nominal.jacobian(q, &mut ws.j);
                self.nominal.jacobian_dot(q, dq, &mut ws.dj);
                let Some(task) = task_space_dynamics(&ws.m, &ws.c, &ws.g, &ws.j, &ws.dj) else {
                    // A singular first pose: leave the weights at zero.
                    return;
                };
                let p = self.nominal.end_effector(q);
                x[..2].copy_from_slice(&[p.x, p.y]);
                g[..2].copy_from_slice(task.gx.as_slice());
                2
            }
        };
        let s = match self.inputs {
            NetworkInputs::Task => &x[..2],
            NetworkInputs::Joint => q.as_slice(),
        };
        if let Some(nets) = self.networks.as_mut() {
            nets.fit_gravity(s, &g[..dim]);
        }
    }

    /// One control tick: tracks `reference` (this tick's position, velocity and acceleration
    /// in the controller's space) from the measured joint state, writes the joint torque
    /// `tau`, then (rbf) advances the weights by one period. Allocation-free.
    pub fn step(
        &mut self,
        reference: &Reference,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &mut DVector<f64>,
    ) {
        if !self.started {
            self.started = true;
            if self.fit_gravity {
                self.fit_gravity_at(q, dq);
            }
        }
        let Self {
            ws, telemetry: tm, ..
        } = self;
        let dim = tm.e.len();

        // Where the arm is, in the controller's space.
        match self.space {
            Space::Task => {
                self.nominal.jacobian(q, &mut ws.j);
                self.nominal.jacobian_dot(q, dq, &mut ws.dj);
                let x = self.nominal.end_effector(q);
                tm.p[0] = x.x;
                tm.p[1] = x.y;
                ws.j.mul_to(dq, &mut tm.dp);
            }
            Space::Joint => {
                tm.p.copy_from(q);
                tm.dp.copy_from(dq);
            }
        }

        // Errors and the sliding variable (paper eq. 10).
        tm.pd.copy_from(&reference.p);
        ws.dpd.copy_from(&reference.v);
        ws.ddpd.copy_from(&reference.a);
        for i in 0..dim {
            tm.e[i] = tm.pd[i] - tm.p[i];
            tm.de[i] = ws.dpd[i] - tm.dp[i];
            ws.dxr[i] = ws.dpd[i] + self.lambda[i] * tm.e[i];
            tm.r[i] = tm.de[i] + self.lambda[i] * tm.e[i];
            ws.ddxr[i] = ws.ddpd[i] + self.lambda[i] * tm.de[i];
        }

        // The model term: networks, nominal model, or nothing.
        match self.kind {
            ControllerKind::Rbf => {
                let (s, z) = (&mut ws.s, &mut ws.z);
                let (pos, vel) = match self.inputs {
                    NetworkInputs::Task => (&tm.p, &tm.dp),
                    NetworkInputs::Joint => (q, dq),
                };
                let sd = s.len();
                for i in 0..sd {
                    s[i] = pos[i];
                    z[i] = pos[i];
                    z[sd + i] = vel[i];
                }
                let nets = self.networks.as_mut().expect("rbf controller has networks");
                let nominal_inertia = if nets.needs_nominal_inertia() {
                    self.nominal.mass_matrix(q, &mut ws.m);
                    match self.space {
                        Space::Joint => ws.m_space.copy_from(&ws.m),
                        // Only Mx is used: C and G may hold anything. At a singular pose the
                        // last Mx stands.
                        Space::Task => {
                            if let Some(task) =
                                task_space_dynamics(&ws.m, &ws.c, &ws.g, &ws.j, &ws.dj)
                            {
                                for a in 0..2 {
                                    for b in 0..2 {
                                        ws.m_space[(a, b)] = task.mx[(a, b)];
                                    }
                                }
                            }
                        }
                    }
                    Some(&ws.m_space)
                } else {
                    None
                };
                nets.evaluate(
                    s,
                    z,
                    nominal_inertia,
                    &mut tm.m_hat,
                    &mut tm.c_hat,
                    &mut tm.g_hat,
                );
            }
            ControllerKind::ComputedTorque | ControllerKind::PdGravity => {
                if self.kind == ControllerKind::ComputedTorque {
                    self.nominal
                        .dynamics(q, dq, &mut ws.m, &mut ws.c, &mut ws.g);
                } else {
                    self.nominal.gravity(q, &mut ws.g);
                }
                match self.space {
                    Space::Joint => {
                        tm.m_hat.copy_from(&ws.m);
                        tm.c_hat.copy_from(&ws.c);
                        tm.g_hat.copy_from(&ws.g);
                    }
                    // At a singular pose the transform is undefined: keep the last estimates.
                    Space::Task => {
                        if let Some(task) = task_space_dynamics(&ws.m, &ws.c, &ws.g, &ws.j, &ws.dj)
                        {
                            for a in 0..2 {
                                for b in 0..2 {
                                    tm.m_hat[(a, b)] = task.mx[(a, b)];
                                    tm.c_hat[(a, b)] = task.cx[(a, b)];
                                }
                                tm.g_hat[a] = task.gx[a];
                            }
                        }
                    }
                }
            }
            ControllerKind::Pd => {}
        }

        // The law (paper eq. 11 for rbf).
        let sliding = matches!(
            self.kind,
            ControllerKind::Rbf | ControllerKind::ComputedTorque
        );
        for a in 0..dim {
            tm.tau_space[a] = if sliding {
                let mut model = tm.g_hat[a];
                for b in 0..dim {
                    model += tm.m_hat[(a, b)] * ws.ddxr[b] + tm.c_hat[(a, b)] * ws.dxr[b];
                }
                model + self.k[a] * tm.r[a] + self.robust[a].apply(tm.r[a])
            } else {
                let gravity = if self.kind == ControllerKind::PdGravity {
                    tm.g_hat[a]
                } else {
                    0.0
                };
                gravity + self.kp[a] * tm.e[a] + self.kd[a] * tm.de[a]
            };
        }

        // To joint torque.
        match self.space {
            Space::Task => ws.j.tr_mul_to(&tm.tau_space, tau),
            Space::Joint => tau.copy_from(&tm.tau_space),
        }

        // Adapt with this tick's bases and signals (MODEL.md's discretisation).
        if let Some(nets) = self.networks.as_mut() {
            nets.adapt(self.period_s, &tm.r, &ws.dxr, &ws.ddxr);
            tm.weight_norms = nets.weight_norms();
        }
    }
}
