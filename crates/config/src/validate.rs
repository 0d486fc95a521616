//! Checks that serde's types cannot express: finiteness, ranges, array lengths against the
//! joint count, which keys each kind needs, and a regular initial pose for task-space control.

use nerve_model::MAX_JOINTS;

use crate::Problem;
use crate::schema::*;

/// The clock's limits: a period of at least 10 us (the plant's wake-up alone takes tens of
/// microseconds on a stock kernel), and of at most a second.
pub const MIN_RATE_HZ: f64 = 1.0;
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// About 115 days: every duration converts to nanoseconds without overflow, and a service
/// meant to run for longer is restarted or run until stopped.
pub const MAX_DURATION_S: f64 = 1e7;
/// Timeouts and hold times: long enough for any start, short enough that time arithmetic in
/// nanoseconds never comes near u64's range.
const MAX_WAIT_S: f64 = 86_400.0;
const MAX_WAIT_MS: f64 = 60_000.0;
const MAX_COUNT: u32 = 1_000_000;

/// All problems of a parsed config (empty: valid).
pub(crate) fn validate(cell: &CellConfig) -> Vec<Problem> {
    let mut c = Checker::default();
    let n = cell.joints();
    robot(&mut c, cell);
    plant(&mut c, cell, n);
    cia402(&mut c, cell, n);
    controller(&mut c, cell, n);
    trajectory(&mut c, cell);
    motion(&mut c, cell);
    commands(&mut c, cell);
    let l = &cell.timing;
    let rate_ok = c.in_range("loop.rate_hz", l.rate_hz, MIN_RATE_HZ, MAX_RATE_HZ);
    if let Some(d) = l.duration_s
        && c.in_range("loop.duration_s", d, f64::MIN_POSITIVE, MAX_DURATION_S)
        && rate_ok
        && l.cycles() == Some(0)
    {
        c.fail(
            "loop.duration_s",
            format!("shorter than one period at {} Hz", l.rate_hz),
        );
    }
    c.positive("output.settle_tolerance", cell.output.settle_tolerance);
    realtime(&mut c, cell, n);
    if cell.output.dir.trim().is_empty() {
        c.fail("output.dir", "must not be empty");
    }
    c.problems
}

#[derive(Default)]
struct Checker {
    problems: Vec<Problem>,
}

impl Checker {
    fn fail(&mut self, key: impl Into<String>, message: impl Into<String>) -> bool {
        self.problems.push(Problem::new(key, message));
        false
    }

    fn finite(&mut self, key: &str, v: f64) -> bool {
        v.is_finite() || self.fail(key, format!("must be a finite number, got {v}"))
    }

    fn positive(&mut self, key: &str, v: f64) -> bool {
        self.finite(key, v) && (v > 0.0 || self.fail(key, format!("must be > 0, got {v}")))
    }

    fn non_negative(&mut self, key: &str, v: f64) -> bool {
        self.finite(key, v) && (v >= 0.0 || self.fail(key, format!("must be >= 0, got {v}")))
    }

    /// `min <= v <= max` (with `min` = f64::MIN_POSITIVE meaning "> 0").
    fn in_range(&mut self, key: &str, v: f64, min: f64, max: f64) -> bool {
        if !self.finite(key, v) {
            return false;
        }
        if v < min {
            return if min == f64::MIN_POSITIVE {
                self.fail(key, format!("must be > 0, got {v}"))
            } else {
                self.fail(key, format!("must be at least {min}, got {v}"))
            };
        }
        v <= max || self.fail(key, format!("must be at most {max}, got {v}"))
    }

    fn count(&mut self, key: &str, v: u32, min: u32, max: u32) -> bool {
        (min..=max).contains(&v) || self.fail(key, format!("must be {min} to {max}, got {v}"))
    }

    /// Each element with `check`; keys are `key[i]`.
    fn each(&mut self, key: &str, values: &[f64], check: fn(&mut Self, &str, f64) -> bool) -> bool {
        let mut ok = true;
        for (i, &v) in values.iter().enumerate() {
            ok &= check(self, &format!("{key}[{i}]"), v);
        }
        ok
    }

    fn length(&mut self, key: &str, len: usize, expected: usize, what: &str) -> bool {
        len == expected || self.fail(key, format!("has {len} values but {what} needs {expected}"))
    }

    fn per_axis(
        &mut self,
        key: &str,
        v: &PerAxis,
        n: usize,
        what: &str,
        check: fn(&mut Self, &str, f64) -> bool,
    ) {
        if let PerAxis::Each(values) = v
            && !self.length(key, values.len(), n, what)
        {
            return;
        }
        self.each(key, v.values(), check);
    }

    fn required<'a, T>(&mut self, key: &str, v: &'a Option<T>, why: &str) -> Option<&'a T> {
        if v.is_none() {
            self.fail(key, format!("missing: required {why}"));
        }
        v.as_ref()
    }

    fn unused<T>(&mut self, key: &str, v: &Option<T>, why: &str) {
        if v.is_some() {
            self.fail(key, format!("not used {why}; remove it"));
        }
    }
}

/// model = "urdf": the URDF gives the inertials; the cell's limits may tighten the URDF's,
/// never loosen them.
fn urdf_robot(c: &mut Checker, cell: &CellConfig) {
    let r = &cell.robot;
    let Some(arm) = &r.arm else {
        return; // the read failed, and said why
    };
    for (key, set) in [
        ("robot.mass", !r.mass.is_empty()),
        ("robot.length", !r.length.is_empty()),
        ("robot.links", r.links != LinkShapeConfig::PointMass),
    ] {
        if set {
            c.fail(
                key,
                "not used with model = \"urdf\" (the URDF gives the arm); remove it",
            );
        }
    }
    let n = arm.joints.len();
    if n > MAX_JOINTS {
        c.fail(
            "robot.urdf",
            format!("{n} moving joints; nerve supports at most {MAX_JOINTS}"),
        );
        return;
    }
    let joint = |i: usize| format!("joint {} ({})", i + 1, arm.joints[i].name);
    const TIGHTEN: &str = "the cell may tighten the URDF's limits, never loosen them";
    // A per-axis value of the cell against the URDF's joint by joint: `over` says how one
    // loosens it.
    let mut within =
        |key: &str, v: &Option<PerAxis>, over: &dyn Fn(usize, f64) -> Option<String>| {
            let Some(v) = v
                .as_ref()
                .filter(|v| v.values().len() == 1 || v.values().len() == n)
            else {
                return;
            };
            for (i, x) in v.resolve(n).into_iter().enumerate() {
                if let Some(why) = over(i, x) {
                    c.fail(format!("{key}[{i}]"), format!("{why}: {TIGHTEN}"));
                }
            }
        };
    within("robot.torque_limit", &r.torque_limit, &|i, t| {
        let effort = arm.joints[i].effort;
        (effort > 0.0 && t > effort).then(|| {
            format!(
                "{t} N m is above the URDF's effort limit of {} ({effort} N m)",
                joint(i)
            )
        })
    });
    within(
        "supervisor.max_joint_position",
        &cell.supervisor.max_joint_position,
        &|i, b| {
            let j = &arm.joints[i];
            (b > j.lower.abs().max(j.upper.abs())).then(|| {
                format!(
                    "{b} rad is beyond the URDF's position limits of {} ([{}, {}])",
                    joint(i),
                    j.lower,
                    j.upper
                )
            })
        },
    );
    within(
        "supervisor.max_joint_velocity",
        &cell.supervisor.max_joint_velocity,
        &|i, v| {
            let limit = arm.joints[i].velocity;
            (limit > 0.0 && v > limit).then(|| {
                format!(
                    "{v} rad/s is above the URDF's velocity limit of {} ({limit} rad/s)",
                    joint(i)
                )
            })
        },
    );
    if let Some(limits) = &r.joint_limits
        && limits.len() == n
    {
        for (i, &[lo, hi]) in limits.iter().enumerate() {
            let j = &arm.joints[i];
            if lo < j.lower || hi > j.upper {
                c.fail(
                    format!("robot.joint_limits[{i}]"),
                    format!(
                        "[{lo}, {hi}] is outside the URDF's position limits of {} ([{}, {}]): \
                         the cell may tighten the URDF's limits, never loosen them",
                        joint(i),
                        j.lower,
                        j.upper
                    ),
                );
            }
        }
    }
}

fn robot(c: &mut Checker, cell: &CellConfig) {
    let r = &cell.robot;
    if r.model == RobotModel::Urdf {
        urdf_robot(c, cell);
    } else {
        for (key, set) in [
            ("robot.urdf", r.urdf.is_some()),
            ("robot.tip", r.tip.is_some()),
        ] {
            if set {
                c.fail(key, "only for model = \"urdf\"; remove it");
            }
        }
    }
    let n = cell.joints();
    if r.model == RobotModel::Urdf {
        // Masses and lengths are the URDF's.
    } else if n == 0 {
        c.fail("robot.mass", "needs one mass per link, got none");
    } else if n > MAX_JOINTS {
        c.fail(
            "robot.mass",
            format!("{n} links; nerve supports at most {MAX_JOINTS}"),
        );
    }
    if r.model == RobotModel::TwoLink && n != 2 {
        c.fail(
            "robot.mass",
            format!("model = \"two_link\" needs 2 masses, got {n}"),
        );
    }
    if r.model == RobotModel::TwoLink && r.links != LinkShapeConfig::PointMass {
        c.fail(
            "robot.links",
            "model = \"two_link\" has point masses; use model = \"planar_chain\" for uniform links",
        );
    }
    if r.model != RobotModel::Urdf {
        c.each("robot.mass", &r.mass, Checker::positive);
        if c.length(
            "robot.length",
            r.length.len(),
            n,
            "one per link (robot.mass)",
        ) {
            c.each("robot.length", &r.length, Checker::positive);
        }
    }
    c.non_negative("robot.gravity", r.gravity);
    if c.length("robot.q0", r.q0.len(), n, "one per joint") {
        c.each("robot.q0", &r.q0, Checker::finite);
    }
    if let Some(dq0) = &r.dq0
        && c.length("robot.dq0", dq0.len(), n, "one per joint")
    {
        c.each("robot.dq0", dq0, Checker::finite);
    }
    if let Some(rate) = &r.torque_rate_limit {
        c.per_axis(
            "robot.torque_rate_limit",
            rate,
            n,
            "one per joint",
            Checker::positive,
        );
    }
    if let Some(limits) = &r.joint_limits
        && c.length(
            "robot.joint_limits",
            limits.len(),
            n,
            "one [lower, upper] per joint",
        )
    {
        for (i, &[lo, hi]) in limits.iter().enumerate() {
            let key = format!("robot.joint_limits[{i}]");
            if c.each(&key, &[lo, hi], Checker::finite) {
                if lo >= hi {
                    c.fail(&key, format!("needs lower < upper, got [{lo}, {hi}]"));
                } else if let Some(&q) = r.q0.get(i) {
                    // Defaults from the URDF end a margin inside its limits (and the
                    // supervisor's |q| bound): the arm may stand in the margin, which
                    // commands may not take it to, but strictly inside the limits (on its
                    // |q| bound it would be stopped at its first sag).
                    let problem = if r.joint_limits_from_urdf {
                        let m = crate::models::URDF_COMMAND_MARGIN;
                        let (lo, hi) = (lo - m, hi + m);
                        (q <= lo || q >= hi).then(|| {
                            format!(
                                "strictly inside ({lo}, {hi}), the URDF's limits (within \
                                 supervisor.max_joint_position)"
                            )
                        })
                    } else {
                        (!(lo..=hi).contains(&q))
                            .then(|| format!("inside robot.joint_limits[{i}] = [{lo}, {hi}]"))
                    };
                    if let Some(needed) = problem {
                        c.fail(
                            "robot.q0",
                            format!("joint {} starts at {q} rad, not {needed}", i + 1),
                        );
                    }
                }
            }
        }
    }
}

fn plant(c: &mut Checker, cell: &CellConfig, n: usize) {
    let p = cell.sim();
    c.count("plant.sim.substeps", p.substeps, 1, 1000);
    c.count(
        "plant.sim.actuation_delay_cycles",
        p.actuation_delay_cycles,
        0,
        1000,
    );
    c.positive("plant.sim.brake_deceleration", p.brake_deceleration);
    if let Some(f) = &p.friction {
        if let Some(v) = &f.viscous {
            c.per_axis(
                "plant.sim.friction.viscous",
                v,
                n,
                "one per joint",
                Checker::non_negative,
            );
        }
        if let Some(v) = &f.coulomb {
            c.per_axis(
                "plant.sim.friction.coulomb",
                v,
                n,
                "one per joint",
                Checker::non_negative,
            );
        }
    }
    for (i, d) in p.disturbance.iter().enumerate() {
        let key = |field: &str| format!("plant.sim.disturbance[{i}].{field}");
        if d.joint == 0 || d.joint > n {
            c.fail(
                key("joint"),
                format!("must name a joint 1 to {n}, got {}", d.joint),
            );
        }
        let why = |kind: &str| format!("for kind = \"{kind}\"");
        match d.kind {
            DisturbanceKind::Constant | DisturbanceKind::Step => {
                let kind = if d.kind == DisturbanceKind::Step {
                    "step"
                } else {
                    "constant"
                };
                if let Some(v) = c.required(&key("value"), &d.value, &why(kind)) {
                    c.finite(&key("value"), *v);
                }
                if d.kind == DisturbanceKind::Step {
                    if let Some(t) = c.required(&key("at_s"), &d.at_s, &why(kind)) {
                        c.non_negative(&key("at_s"), *t);
                    }
                } else {
                    c.unused(&key("at_s"), &d.at_s, &why(kind));
                }
                c.unused(&key("amplitude"), &d.amplitude, &why(kind));
                c.unused(&key("omega_rad_s"), &d.omega_rad_s, &why(kind));
                c.unused(&key("phase_rad"), &d.phase_rad, &why(kind));
            }
            DisturbanceKind::Sine => {
                if let Some(v) = c.required(&key("amplitude"), &d.amplitude, &why("sine")) {
                    c.finite(&key("amplitude"), *v);
                }
                if let Some(v) = c.required(&key("omega_rad_s"), &d.omega_rad_s, &why("sine")) {
                    c.non_negative(&key("omega_rad_s"), *v);
                }
                if let Some(v) = d.phase_rad {
                    c.finite(&key("phase_rad"), v);
                }
                c.unused(&key("value"), &d.value, &why("sine"));
                c.unused(&key("at_s"), &d.at_s, &why("sine"));
            }
        }
    }
    for (i, p) in p.payload.iter().enumerate() {
        let key = |field: &str| format!("plant.sim.payload[{i}].{field}");
        c.non_negative(&key("at_s"), p.at_s);
        if p.link == 0 || p.link > n {
            c.fail(
                key("link"),
                format!("must name a link 1 to {n}, got {}", p.link),
            );
        }
        c.positive(&key("mass"), p.mass);
    }
}

fn controller(c: &mut Checker, cell: &CellConfig, n: usize) {
    let ctl = &cell.controller;
    let dim = cell.space_dim();
    if ctl.space == Space::Task && cell.robot.model == RobotModel::Urdf {
        c.fail(
            "controller.space",
            "\"task\" is the planar end-effector position; task space on a spatial arm (its \
             tip's pose) is not built yet: use space = \"joint\"",
        );
    } else if ctl.space == Space::Task && n != 2 {
        c.fail(
            "controller.space",
            format!("\"task\" needs a two-joint arm (the task space is the planar end-effector position), the robot has {n} joints; use space = \"joint\""),
        );
    }
    let kind = match ctl.kind {
        ControllerKind::Rbf => "rbf",
        ControllerKind::Pd => "pd",
        ControllerKind::PdGravity => "pd_gravity",
        ControllerKind::ComputedTorque => "computed_torque",
    };
    let why = format!("by controller kind = \"{kind}\"");
    let axes = "the controller's space";
    let sliding = matches!(
        ctl.kind,
        ControllerKind::Rbf | ControllerKind::ComputedTorque
    );
    if sliding {
        if let Some(v) = c.required("controller.lambda", &ctl.lambda, &why) {
            c.per_axis("controller.lambda", v, dim, axes, Checker::positive);
        }
        if let Some(v) = c.required("controller.k", &ctl.k, &why) {
            c.per_axis("controller.k", v, dim, axes, Checker::non_negative);
        }
        match ctl.robust {
            RobustKind::None => {
                c.unused("controller.ks", &ctl.ks, "with robust = \"none\"");
                c.unused("controller.phi", &ctl.phi, "with robust = \"none\"");
            }
            RobustKind::Sign | RobustKind::BoundaryLayer => {
                if let Some(ks) = c.required("controller.ks", &ctl.ks, "with a robust term") {
                    c.per_axis("controller.ks", ks, dim, axes, Checker::non_negative);
                }
                if ctl.robust == RobustKind::BoundaryLayer {
                    if let Some(phi) = c.required(
                        "controller.phi",
                        &ctl.phi,
                        "for robust = \"boundary_layer\"",
                    ) {
                        c.positive("controller.phi", *phi);
                    }
                } else {
                    c.unused("controller.phi", &ctl.phi, "with robust = \"sign\"");
                }
            }
        }
        c.unused("controller.kp", &ctl.kp, &why);
        c.unused("controller.kd", &ctl.kd, &why);
    } else {
        if let Some(v) = c.required("controller.kp", &ctl.kp, &why) {
            c.per_axis("controller.kp", v, dim, axes, Checker::non_negative);
        }
        if let Some(v) = c.required("controller.kd", &ctl.kd, &why) {
            c.per_axis("controller.kd", v, dim, axes, Checker::non_negative);
        }
        c.unused("controller.lambda", &ctl.lambda, &why);
        c.unused("controller.k", &ctl.k, &why);
        c.unused("controller.ks", &ctl.ks, &why);
        c.unused("controller.phi", &ctl.phi, &why);
        if ctl.robust != RobustKind::None {
            c.fail("controller.robust", format!("not used {why}; remove it"));
        }
    }
    if ctl.kind == ControllerKind::Rbf {
        if let Some(rbf) = c.required(
            "controller.rbf",
            &ctl.rbf,
            "section [controller.rbf] for kind = \"rbf\"",
        ) {
            rbf_section(c, rbf, ctl.space);
            if rbf.placement == Placement::Auto && cell.trajectory.kind == TrajectoryKind::Hold {
                c.fail(
                    "controller.rbf.placement",
                    "\"auto\" places the centres over the trajectory, and [trajectory] kind = \"hold\" has none; use placement = \"fixed\"",
                );
            }
        }
    } else {
        c.unused("controller.rbf", &ctl.rbf, &why);
    }
    if let Some(nom) = &ctl.nominal {
        if let Some(m) = &nom.mass
            && c.length("controller.nominal.mass", m.len(), n, "one per link")
        {
            c.each("controller.nominal.mass", m, Checker::positive);
        }
        if nom.length.is_some() && cell.robot.model == RobotModel::Urdf {
            c.fail(
                "controller.nominal.length",
                "a URDF arm's geometry is its URDF's: [controller.nominal] sets its bodies' \
                 masses (each body's inertia scaled with it) and gravity, not lengths",
            );
        } else if let Some(l) = &nom.length
            && c.length("controller.nominal.length", l.len(), n, "one per link")
        {
            c.each("controller.nominal.length", l, Checker::positive);
        }
        if let Some(g) = nom.gravity {
            c.non_negative("controller.nominal.gravity", g);
        }
    }
    // The task-space controllers invert J at every tick: refuse to start on a singularity.
    if ctl.space == Space::Task
        && n == 2
        && cell.robot.q0.len() == 2
        && cell.robot.q0[1].is_finite()
    {
        let s2 = cell.robot.q0[1].sin();
        if s2.abs() < 1e-3 {
            c.fail(
                "robot.q0",
                format!(
                    "singular initial pose for a task-space controller: q2 = {} rad gives det J = l1 l2 sin q2 = {:.2e}; bend the elbow",
                    cell.robot.q0[1],
                    cell.robot.length.first().unwrap_or(&1.0) * cell.robot.length.get(1).unwrap_or(&1.0) * s2
                ),
            );
        }
    }
}

fn rbf_section(c: &mut Checker, rbf: &RbfConfig, space: Space) {
    if space == Space::Joint && rbf.inputs == NetworkInputs::Task {
        c.fail(
            "controller.rbf.inputs",
            "\"task\" inputs need controller.space = \"task\"; use \"joint\"",
        );
    }
    if rbf.nodes == 0 || rbf.nodes > 1000 {
        c.fail(
            "controller.rbf.nodes",
            format!("must be 1 to 1000, got {}", rbf.nodes),
        );
    }
    match rbf.placement {
        Placement::Fixed => {
            let why = "with placement = \"fixed\"";
            if let Some(w) = c.required("controller.rbf.width", &rbf.width, why) {
                c.positive("controller.rbf.width", *w);
            }
            for (key, range) in [
                ("controller.rbf.position_centres", &rbf.position_centres),
                ("controller.rbf.velocity_centres", &rbf.velocity_centres),
            ] {
                if let Some(range) = c.required(key, range, why) {
                    c.each(key, range, Checker::finite);
                }
            }
            c.unused("controller.rbf.margin", &rbf.margin, why);
            c.unused(
                "controller.rbf.width_per_spacing",
                &rbf.width_per_spacing,
                why,
            );
        }
        Placement::Auto => {
            // The box comes from the reference, which lives in the controller's space.
            if space == Space::Task && rbf.inputs == NetworkInputs::Joint {
                c.fail(
                    "controller.rbf.placement",
                    "\"auto\" places centres over the reference, which is in task space here; use inputs = \"task\" or placement = \"fixed\"",
                );
            }
            if let Some(m) = rbf.margin {
                c.non_negative("controller.rbf.margin", m);
            }
            if let Some(w) = rbf.width_per_spacing {
                c.positive("controller.rbf.width_per_spacing", w);
            }
        }
    }
    c.non_negative("controller.rbf.gain_m", rbf.gain_m);
    c.non_negative("controller.rbf.gain_c", rbf.gain_c);
    c.non_negative("controller.rbf.gain_g", rbf.gain_g);
    c.non_negative("controller.rbf.leakage", rbf.leakage);
    if let Some(w) = rbf.max_weight_norm {
        c.positive("controller.rbf.max_weight_norm", w);
    }
    if let Some([lo, hi]) = rbf.inertia_bounds {
        let key = "controller.rbf.inertia_bounds";
        if c.each(key, &[lo, hi], Checker::positive) && lo >= hi {
            c.fail(key, format!("needs lo < hi, got [{lo}, {hi}]"));
        }
    }
}

fn trajectory(c: &mut Checker, cell: &CellConfig) {
    let t = &cell.trajectory;
    let (n, dim, space) = (cell.joints(), cell.space_dim(), cell.controller.space);
    let kind = t.kind.name();
    let why = format!("for trajectory kind = \"{kind}\"");
    let (uses_circle, uses_sine, uses_min_jerk) = match t.kind {
        TrajectoryKind::Hold => (false, false, false),
        TrajectoryKind::Circle => (true, false, false),
        TrajectoryKind::JointSine => (false, true, false),
        TrajectoryKind::MinJerk => (false, false, true),
    };
    if uses_circle && space != Space::Task {
        c.fail(
            "trajectory.kind",
            "\"circle\" is a task-space path; the controller's space is \"joint\"",
        );
    }
    if uses_sine && space != Space::Joint {
        c.fail(
            "trajectory.kind",
            "\"joint_sine\" is a joint-space path; the controller's space is \"task\"",
        );
    }
    let field = |c: &mut Checker, key: &str, present: bool, used: bool| -> bool {
        match (present, used) {
            (false, true) => c.fail(
                format!("trajectory.{key}"),
                format!("missing: required {why}"),
            ),
            (true, false) => c.fail(
                format!("trajectory.{key}"),
                format!("not used {why}; remove it"),
            ),
            (present, _) => present,
        }
    };
    if field(c, "centre", t.centre.is_some(), uses_circle) {
        c.each(
            "trajectory.centre",
            t.centre.as_ref().unwrap(),
            Checker::finite,
        );
    }
    if field(c, "radius", t.radius.is_some(), uses_circle) {
        c.positive("trajectory.radius", t.radius.unwrap());
    }
    if field(
        c,
        "frequency_hz",
        t.frequency_hz.is_some(),
        uses_circle || uses_sine,
    ) {
        let f = t.frequency_hz.as_ref().unwrap();
        if uses_circle && !matches!(f, PerAxis::All(_)) {
            c.fail(
                "trajectory.frequency_hz",
                "a circle has one frequency: write a single number",
            );
        } else {
            c.per_axis(
                "trajectory.frequency_hz",
                f,
                n,
                "one per joint",
                Checker::non_negative,
            );
        }
    }
    for (key, v) in [("offset", &t.offset), ("amplitude", &t.amplitude)] {
        if field(c, key, v.is_some(), uses_sine) {
            c.per_axis(
                &format!("trajectory.{key}"),
                v.as_ref().unwrap(),
                n,
                "one per joint",
                Checker::finite,
            );
        }
    }
    if let Some(p) = &t.phase_rad
        && field(c, "phase_rad", true, uses_sine)
    {
        c.per_axis(
            "trajectory.phase_rad",
            p,
            n,
            "one per joint",
            Checker::finite,
        );
    }
    for (key, v) in [("start", &t.start), ("goal", &t.goal)] {
        if field(c, key, v.is_some(), uses_min_jerk) {
            let v = v.as_ref().unwrap();
            let k = format!("trajectory.{key}");
            if c.length(&k, v.len(), dim, "the controller's space") {
                c.each(&k, v, Checker::finite);
            }
        }
    }
    if let Some(s) = t.start_s
        && field(c, "start_s", true, uses_min_jerk)
    {
        c.non_negative("trajectory.start_s", s);
    }
    if field(c, "duration_s", t.duration_s.is_some(), uses_min_jerk) {
        c.positive("trajectory.duration_s", t.duration_s.unwrap());
    }
}

fn realtime(c: &mut Checker, cell: &CellConfig, n: usize) {
    let l = &cell.timing;
    c.in_range(
        "loop.start_timeout_s",
        l.start_timeout_s,
        f64::MIN_POSITIVE,
        MAX_WAIT_S,
    );
    if l.supervisor.wait == WaitKind::Event {
        c.fail(
            "loop.supervisor.wait",
            "\"event\" is not available to the supervisor (it listens to three streams and \
             nobody notifies it); use \"sleep\" or \"spin\"",
        );
    }
    for (name, p) in [
        ("plant", &l.plant),
        ("controller", &l.controller),
        ("supervisor", &l.supervisor),
    ] {
        c.in_range(
            &format!("loop.{name}.poll_us"),
            p.poll_us,
            f64::MIN_POSITIVE,
            1e6,
        );
        if let Some(prio) = p.priority
            && !(1..=99).contains(&prio)
        {
            c.fail(
                format!("loop.{name}.priority"),
                format!("SCHED_FIFO priorities are 1 to 99, got {prio}"),
            );
        }
    }
    if let Some(limit) = &cell.robot.torque_limit {
        c.per_axis(
            "robot.torque_limit",
            limit,
            n,
            "one per joint",
            Checker::positive,
        );
    }
    let p = &cell.plant;
    c.count("plant.max_missed_cycles", p.max_missed_cycles, 1, MAX_COUNT);
    c.in_range("plant.miss_fade_s", p.miss_fade_s, f64::MIN_POSITIVE, 60.0);
    if let Some(damping) = p.miss_damping_s
        && c.in_range("plant.miss_damping_s", damping, f64::MIN_POSITIVE, 60.0)
        && cell.timing.rate_hz.is_finite()
        && cell.timing.rate_hz > 0.0
    {
        let periods = cell.min_miss_damping_periods();
        if damping * cell.timing.rate_hz < periods {
            c.fail(
                "plant.miss_damping_s",
                format!(
                    "must be at least {periods} periods ({} s at {} Hz): with {} period(s) of \
                     actuation delay a faster brake overshoots, got {damping}",
                    periods / cell.timing.rate_hz,
                    cell.timing.rate_hz,
                    cell.actuation_delay_periods(),
                ),
            );
        }
    }
    if c.positive("plant.deadline_fraction", p.deadline_fraction) && p.deadline_fraction >= 1.0 {
        c.fail(
            "plant.deadline_fraction",
            format!(
                "must be below 1 (a fraction of the period), got {}",
                p.deadline_fraction
            ),
        );
    }
    if c.positive("plant.measure_fraction", p.measure_fraction) && p.measure_fraction >= 1.0 {
        c.fail(
            "plant.measure_fraction",
            format!(
                "must be below 1 (the controller needs the rest of the torque window), got {}",
                p.measure_fraction
            ),
        );
    }
    c.in_range("plant.safe_stop_hold_s", p.safe_stop_hold_s, 0.0, 3600.0);
    c.in_range(
        "plant.end_timeout_s",
        p.end_timeout_s,
        f64::MIN_POSITIVE,
        MAX_WAIT_S,
    );
    c.positive("plant.rest_velocity", p.rest_velocity);
    c.in_range("plant.rest_hold_s", p.rest_hold_s, 0.0, 3600.0);
    c.in_range(
        "plant.lockstep_timeout_s",
        p.lockstep_timeout_s,
        f64::MIN_POSITIVE,
        MAX_WAIT_S,
    );
    let s = &cell.supervisor;
    if let Some(v) = s.max_tracking_error {
        c.positive("supervisor.max_tracking_error", v);
    }
    for (key, v) in [
        ("supervisor.max_joint_position", &s.max_joint_position),
        ("supervisor.max_joint_velocity", &s.max_joint_velocity),
        ("supervisor.max_torque", &s.max_torque),
    ] {
        if let Some(v) = v {
            c.per_axis(key, v, n, "one per joint", Checker::positive);
        }
    }
    c.in_range("supervisor.grace_s", s.grace_s, 0.0, MAX_DURATION_S);
    c.in_range(
        "supervisor.max_saturated_s",
        s.max_saturated_s,
        f64::MIN_POSITIVE,
        MAX_DURATION_S,
    );
    // Bounds the rest of the cell must fit inside: a commandable range the position bound
    // would stop at, a motion limit the velocity bound would stop at.
    if let (Some(limits), Some(bound)) = (&cell.robot.joint_limits, &s.max_joint_position)
        && limits.len() == n
        && axes_fit(bound, n)
    {
        let bound = bound.resolve(n);
        for (i, [lo, hi]) in limits.iter().enumerate() {
            if lo.abs() >= bound[i] || hi.abs() >= bound[i] {
                c.fail(
                    format!("robot.joint_limits[{i}]"),
                    format!(
                        "[{lo}, {hi}] reaches supervisor.max_joint_position ({}): a target at the limit would stop the cell; keep the limits inside the bound",
                        bound[i]
                    ),
                );
            }
        }
    }
    if cell.controller.space == Space::Joint
        && let (Some(motion), Some(bound)) = (&cell.motion, &s.max_joint_velocity)
        && axes_fit(&motion.max_velocity, n)
        && axes_fit(bound, n)
    {
        let (limit, bound) = (motion.max_velocity.resolve(n), bound.resolve(n));
        for i in 0..n {
            if limit[i] >= bound[i] {
                c.fail(
                    "motion.max_velocity",
                    format!(
                        "joint {}: {} rad/s reaches supervisor.max_joint_velocity ({} rad/s): a motion at its limit would stop the cell",
                        i + 1,
                        limit[i],
                        bound[i]
                    ),
                );
            }
        }
    }
    c.count(
        "supervisor.debounce_cycles",
        s.debounce_cycles,
        1,
        MAX_COUNT,
    );
    // A verdict answers the state of the tick before, so anything under two periods would
    // call a healthy peer silent.
    let two_periods_ms = 2e3 / l.rate_hz;
    for (key, v) in [
        ("supervisor.heartbeat_timeout_ms", s.heartbeat_timeout_ms),
        ("supervisor.plant_timeout_ms", s.plant_timeout_ms),
    ] {
        if c.in_range(key, v, f64::MIN_POSITIVE, MAX_WAIT_MS)
            && l.rate_hz.is_finite()
            && l.rate_hz > 0.0
            && v < two_periods_ms
        {
            c.fail(
                key,
                format!(
                    "must be at least two periods ({two_periods_ms} ms at {} Hz), got {v}",
                    l.rate_hz
                ),
            );
        }
    }
    c.in_range(
        "supervisor.histogram_interval_s",
        s.histogram_interval_s,
        f64::MIN_POSITIVE,
        3600.0,
    );
    c.in_range(
        "supervisor.flight_recorder_s",
        s.flight_recorder_s,
        0.0,
        600.0,
    );
    // The supervisor records the estimates of every n-th tick (it divides by n) and rotates
    // the recording every so many ticks.
    if !(1..=1_000_000).contains(&s.record_telemetry_every) {
        c.fail(
            "supervisor.record_telemetry_every",
            format!(
                "must be 1 (every tick) to 1000000, got {}",
                s.record_telemetry_every
            ),
        );
    }
    c.in_range(
        "supervisor.recording_rotate_s",
        s.recording_rotate_s,
        f64::MIN_POSITIVE,
        MAX_WAIT_S,
    );
    if s.recording_keep > 100_000 {
        c.fail(
            "supervisor.recording_keep",
            format!("must be at most 100000, got {}", s.recording_keep),
        );
    }
    if let Some(ns) = &cell.ipc.namespace
        && (ns.is_empty()
            || ns.len() > 64
            || !ns
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_'))
    {
        c.fail(
            "ipc.namespace",
            format!("must be 1 to 64 characters of [A-Za-z0-9_-], got {ns:?}"),
        );
    }
    for (key, v) in [
        ("faults.nan_torque_at_s", cell.faults.nan_torque_at_s),
        (
            "faults.controller_silent_at_s",
            cell.faults.controller_silent_at_s,
        ),
        ("faults.loop_stall_at_s", cell.faults.loop_stall_at_s),
    ] {
        if let Some(v) = v {
            c.in_range(key, v, 0.0, MAX_WAIT_S);
        }
    }
}

/// Whether a per-axis value has `n` values (one for all, or exactly `n`).
fn axes_fit(v: &PerAxis, n: usize) -> bool {
    match v {
        PerAxis::All(_) => true,
        PerAxis::Each(values) => values.len() == n,
    }
}

/// The generator's limits (always needed: every reference comes out of it, the end of
/// every run included).
fn motion(c: &mut Checker, cell: &CellConfig) {
    let dim = cell.space_dim();
    let Some(m) = c.required(
        "motion",
        &cell.motion,
        "section [motion]: the limits every reference is generated within (max_velocity, \
         max_acceleration, max_jerk: one value, or one per axis of the controller's space)",
    ) else {
        return;
    };
    let axes = "the controller's space";
    c.per_axis(
        "motion.max_velocity",
        &m.max_velocity,
        dim,
        axes,
        Checker::positive,
    );
    c.per_axis(
        "motion.max_acceleration",
        &m.max_acceleration,
        dim,
        axes,
        Checker::positive,
    );
    c.per_axis("motion.max_jerk", &m.max_jerk, dim, axes, Checker::positive);
    c.positive("motion.tolerance", m.tolerance);
    if m.start == StartKind::Step && cell.trajectory.kind == TrajectoryKind::Hold {
        c.fail(
            "motion.start",
            "\"step\" starts a trajectory at t = 0, and [trajectory] kind = \"hold\" has none; use \"approach\"",
        );
    }
}

fn commands(c: &mut Checker, cell: &CellConfig) {
    let k = &cell.commands;
    let n = cell.joints();
    c.in_range(
        "commands.client_timeout_ms",
        k.client_timeout_ms,
        1.0,
        MAX_WAIT_MS,
    );
    c.in_range(
        "commands.servo_max_age_ms",
        k.servo_max_age_ms,
        f64::MIN_POSITIVE,
        MAX_WAIT_MS,
    );
    // At least two ticks: a servo segment is a polynomial sampled at its ticks.
    c.in_range(
        "commands.servo_lookahead_ms",
        k.servo_lookahead_ms,
        2e3 / cell.timing.rate_hz.max(1.0),
        1000.0,
    );
    c.count("commands.max_clients", k.max_clients, 1, 64);
    if let Some(g) = &k.group
        && (g.is_empty()
            || g.len() > 32
            || !g
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '-' | '_' | '.')))
    {
        c.fail(
            "commands.group",
            format!("must be a group name (1 to 32 of [A-Za-z0-9._-]), got {g:?}"),
        );
    }
    if !k.socket_dir.starts_with('/') {
        c.fail(
            "commands.socket_dir",
            format!("must be an absolute path, got {:?}", k.socket_dir),
        );
    }
    if k.script.len() > MAX_SCRIPT {
        c.fail(
            "commands.script",
            format!(
                "{} commands; a script holds at most {MAX_SCRIPT}",
                k.script.len()
            ),
        );
    }
    if cell.timing.rate_hz.is_finite() && cell.timing.rate_hz > 0.0 {
        let mut ticks: Vec<u64> = k
            .script
            .iter()
            .map(|s| (s.at_s * cell.timing.rate_hz).round() as u64)
            .collect();
        ticks.sort_unstable();
        if let Some(w) = ticks
            .windows(MAX_COMMANDS_PER_TICK + 1)
            .find(|w| w[0] == w[MAX_COMMANDS_PER_TICK])
        {
            c.fail(
                "commands.script",
                format!(
                    "more than {MAX_COMMANDS_PER_TICK} commands at tick {} (the loop takes at most {MAX_COMMANDS_PER_TICK} a tick)",
                    w[0]
                ),
            );
        }
    }
    let mut previous = 0.0;
    for (i, s) in k.script.iter().enumerate() {
        let key = |f: &str| format!("commands.script[{i}].{f}");
        if c.in_range(&key("at_s"), s.at_s, 0.0, MAX_DURATION_S) {
            if s.at_s < previous {
                c.fail(
                    key("at_s"),
                    format!("{} s comes before the command above it ({previous} s): write the script in time order", s.at_s),
                );
            }
            if let Some(d) = cell.timing.duration_s
                && s.at_s >= d
            {
                c.fail(
                    key("at_s"),
                    format!("{} s is not inside the run's {d} s", s.at_s),
                );
            }
            previous = s.at_s;
        }
        let why = format!("for kind = \"{}\"", s.kind.name());
        let target = |c: &mut Checker, key: &str, v: &[f64], space: Space| {
            let (len, what) = match space {
                Space::Joint => (n, "one per joint"),
                Space::Task => (2, "the planar task space"),
            };
            if space == Space::Task && n != 2 {
                c.fail(
                    key,
                    format!("task-space targets need a two-joint arm; the robot has {n} joints"),
                );
            } else if c.length(key, v.len(), len, what) {
                c.each(key, v, Checker::finite);
            }
        };
        match s.kind {
            ScriptKind::Move => {
                match (&s.joints, &s.task) {
                    (Some(j), None) => target(c, &key("joints"), j, Space::Joint),
                    (None, Some(t)) => target(c, &key("task"), t, Space::Task),
                    (None, None) => {
                        c.fail(
                            key("joints"),
                            format!("missing: `joints` or `task` is required {why}"),
                        );
                    }
                    (Some(_), Some(_)) => {
                        c.fail(key("task"), "give `joints` or `task`, not both");
                    }
                }
                c.unused(&key("joint_points"), &s.joint_points, &why);
                c.unused(&key("task_points"), &s.task_points, &why);
            }
            ScriptKind::Waypoints => {
                let (points, space, name) = match (&s.joint_points, &s.task_points) {
                    (Some(p), None) => (Some(p), Space::Joint, "joint_points"),
                    (None, Some(p)) => (Some(p), Space::Task, "task_points"),
                    (None, None) => {
                        c.fail(
                            key("joint_points"),
                            format!("missing: `joint_points` or `task_points` is required {why}"),
                        );
                        (None, Space::Joint, "")
                    }
                    (Some(_), Some(_)) => {
                        c.fail(
                            key("task_points"),
                            "give `joint_points` or `task_points`, not both",
                        );
                        (None, Space::Joint, "")
                    }
                };
                if let Some(points) = points {
                    if points.is_empty() || points.len() > MAX_WAYPOINTS {
                        c.fail(
                            key(name),
                            format!(
                                "must hold 1 to {MAX_WAYPOINTS} points, got {}",
                                points.len()
                            ),
                        );
                    }
                    for (p, v) in points.iter().enumerate() {
                        target(c, &format!("{}[{p}]", key(name)), v, space);
                    }
                }
                c.unused(&key("joints"), &s.joints, &why);
                c.unused(&key("task"), &s.task, &why);
            }
            ScriptKind::Hold | ScriptKind::Trajectory => {
                c.unused(&key("joints"), &s.joints, &why);
                c.unused(&key("task"), &s.task, &why);
                c.unused(&key("joint_points"), &s.joint_points, &why);
                c.unused(&key("task_points"), &s.task_points, &why);
                if s.kind == ScriptKind::Trajectory && cell.trajectory.kind == TrajectoryKind::Hold
                {
                    c.fail(key("kind"), "\"trajectory\" plays [trajectory], and this cell has none (kind = \"hold\")");
                }
            }
        }
        for (name, v) in [
            ("velocity_scaling", s.velocity_scaling),
            ("acceleration_scaling", s.acceleration_scaling),
        ] {
            if let Some(v) = v {
                if matches!(s.kind, ScriptKind::Hold) {
                    c.fail(key(name), format!("not used {why}; remove it"));
                } else if c.finite(&key(name), v) && !(v > 0.0 && v <= 1.0) {
                    c.fail(key(name), format!("must be in (0, 1], got {v}"));
                }
            }
        }
    }
}

/// The real-time plant clamps every torque to `robot.torque_limit`: it must have one.
pub(crate) fn realtime_plant(cell: &CellConfig) -> Vec<Problem> {
    let mut c = Checker::default();
    if cell.robot.torque_limit.is_none() {
        c.fail(
            "robot.torque_limit",
            "missing: required to run the real-time plant, which clamps every torque to it \
             whatever the controller sends (one value in N m, or one per joint)",
        );
    }
    let s = &cell.supervisor;
    let unit = match cell.controller.space {
        Space::Task => "m",
        Space::Joint => "rad",
    };
    for (key, present, what) in [
        (
            "supervisor.max_tracking_error",
            s.max_tracking_error.is_some(),
            format!("the |e| bound, {unit}"),
        ),
        (
            "supervisor.max_joint_position",
            s.max_joint_position.is_some(),
            "the |q| bound, rad per joint".to_owned(),
        ),
        (
            "supervisor.max_joint_velocity",
            s.max_joint_velocity.is_some(),
            "the |dq| bound, rad/s per joint".to_owned(),
        ),
    ] {
        if !present {
            c.fail(
                key,
                format!(
                    "missing: required to run the real-time plant ({what}): a supervisor \
                     without bounds would let a diverging loop run to its end"
                ),
            );
        }
    }
    c.problems
}

/// A drive-sim fault named by a joint and an amount (0 to `max`): each needs the other.
fn joint_and_amount(
    c: &mut Checker,
    (joint_key, joint): (&str, Option<usize>),
    (amount_key, amount): (&str, Option<f64>),
    max: f64,
) {
    let key = |k: &str| format!("drive_sim.faults.{k}");
    match (joint, amount) {
        (Some(_), Some(v)) => {
            c.in_range(&key(amount_key), v, 0.0, max);
        }
        (Some(_), None) => {
            c.fail(
                key(amount_key),
                format!("missing: required with {}", key(joint_key)),
            );
        }
        (None, Some(_)) => {
            c.fail(
                key(joint_key),
                format!("missing: required with {}", key(amount_key)),
            );
        }
        (None, None) => {}
    }
}

/// The drives of a CiA 402 cell and their simulator: what can be checked without the
/// protocol crate (the bus load and the torque-fits-per-mille checks live with the protocol,
/// nerve-cia402, and run when a process loads the cell).
fn cia402(c: &mut Checker, cell: &CellConfig, n: usize) {
    let adapter = cell.plant.adapter;
    let drive_sim = &cell.drive_sim;
    let Some(cfg) = &cell.plant.cia402 else {
        if adapter == AdapterKind::Cia402 {
            c.fail(
                "plant.cia402",
                "missing: required for adapter = \"cia402\" (the bus and one [[plant.cia402.drive]] per joint)",
            );
        }
        if drive_sim.enabled {
            c.fail(
                "drive_sim.enabled",
                "simulated drives need adapter = \"cia402\" and its [plant.cia402]",
            );
        }
        return;
    };
    if adapter != AdapterKind::Cia402 {
        c.fail(
            "plant.cia402",
            format!("not used with adapter = \"{adapter}\"; remove it or set adapter = \"cia402\""),
        );
    }
    match cfg.bus {
        BusKind::Socketcan => {
            if cfg.interface.as_deref().is_none_or(str::is_empty) {
                c.fail(
                    "plant.cia402.interface",
                    "missing: required for bus = \"socketcan\" (e.g. \"can0\")",
                );
            }
            c.unused("plant.cia402.group", &cfg.group, "with bus = \"socketcan\"");
            c.unused("plant.cia402.port", &cfg.port, "with bus = \"socketcan\"");
        }
        BusKind::UdpMulticast => {
            c.unused(
                "plant.cia402.interface",
                &cfg.interface,
                "with bus = \"udp_multicast\"",
            );
            if let Some(g) = &cfg.group {
                match g.parse::<std::net::IpAddr>() {
                    Ok(ip) if ip.is_multicast() => {}
                    Ok(_) => {
                        c.fail(
                            "plant.cia402.group",
                            format!("{g} is not a multicast address"),
                        );
                    }
                    Err(_) => {
                        c.fail("plant.cia402.group", format!("{g:?} is not an IP address"));
                    }
                }
            }
            if cfg.port == Some(0) {
                c.fail("plant.cia402.port", "must be 1 to 65535, got 0");
            }
        }
    }
    c.count("plant.cia402.bitrate", cfg.bitrate, 10_000, 1_000_000);
    c.count("plant.cia402.master_node", cfg.master_node as u32, 1, 127);
    c.count("plant.cia402.heartbeat_ms", cfg.heartbeat_ms, 1, 60_000);
    c.count("plant.cia402.sdo_timeout_ms", cfg.sdo_timeout_ms, 1, 60_000);
    let period_ms = 1e3 / cell.timing.rate_hz;
    if c.count(
        "plant.cia402.operation_enable_ms",
        cfg.operation_enable_ms,
        1,
        60_000,
    ) && period_ms.is_finite()
        && f64::from(cfg.operation_enable_ms) < 3.0 * period_ms
    {
        c.fail(
            "plant.cia402.operation_enable_ms",
            format!(
                "must be at least three periods ({} ms): a drive shows operation enabled in \
                 the statusword that answers a later SYNC; got {}",
                3.0 * period_ms,
                cfg.operation_enable_ms
            ),
        );
    }
    c.count("plant.cia402.brake_check_ms", cfg.brake_check_ms, 0, 60_000);
    c.positive("plant.cia402.brake_slip_rad", cfg.brake_slip_rad);
    if c.count(
        "plant.cia402.drive_consumer_ms",
        cfg.drive_consumer_ms,
        1,
        65_535,
    ) && cfg.drive_consumer_ms <= cfg.heartbeat_ms
    {
        c.fail(
            "plant.cia402.drive_consumer_ms",
            format!(
                "must exceed heartbeat_ms ({}), or the drives stop while the master is alive; got {}",
                cfg.heartbeat_ms, cfg.drive_consumer_ms
            ),
        );
    }
    let mut joints = vec![0usize; n];
    let mut nodes = std::collections::BTreeSet::new();
    for (i, d) in cfg.drive.iter().enumerate() {
        let key = |f: &str| format!("plant.cia402.drive[{i}].{f}");
        if d.joint == 0 || d.joint > n {
            c.fail(
                key("joint"),
                format!("must name a joint 1 to {n}, got {}", d.joint),
            );
        } else {
            joints[d.joint - 1] += 1;
        }
        if c.count(&key("node"), d.node as u32, 1, 127) {
            if d.node == cfg.master_node {
                c.fail(
                    key("node"),
                    format!(
                        "{} is the master's own node id (plant.cia402.master_node)",
                        d.node
                    ),
                );
            } else if !nodes.insert(d.node) {
                c.fail(
                    key("node"),
                    format!("node {} is used by another drive", d.node),
                );
            }
        }
        c.positive(&key("gear_ratio"), d.gear_ratio);
        if d.increments_per_rev == 0 {
            c.fail(key("increments_per_rev"), "must be at least 1");
        }
        if d.direction != 1 && d.direction != -1 {
            c.fail(
                key("direction"),
                format!("must be 1 or -1, got {}", d.direction),
            );
        }
        c.finite(&key("offset_rad"), d.offset_rad);
        if d.rated_torque_mnm == Some(0) {
            c.fail(key("rated_torque_mnm"), "must be > 0");
        }
        if drive_sim.enabled && d.rated_torque_mnm.is_none() {
            c.fail(
                key("rated_torque_mnm"),
                "missing: required with [drive_sim] enabled (the simulated drive reports it in 0x6076)",
            );
        }
    }
    for (j, count) in joints.iter().enumerate() {
        match count {
            1 => {}
            0 => {
                c.fail(
                    "plant.cia402.drive",
                    format!("joint {} has no drive", j + 1),
                );
            }
            _ => {
                c.fail(
                    "plant.cia402.drive",
                    format!("joint {} has {count} drives", j + 1),
                );
            }
        }
    }
    if let Some(q) = &drive_sim.initial_q
        && c.length("drive_sim.initial_q", q.len(), n, "one per joint")
    {
        c.each("drive_sim.initial_q", q, Checker::finite);
    }
    if let Some(ms) = drive_sim.sync_timeout_ms {
        c.in_range("drive_sim.sync_timeout_ms", ms, 0.001, 60_000.0);
    }
    let f = &drive_sim.faults;
    for (key, joint) in [
        ("drive_sim.faults.silent_joint", f.silent_joint),
        ("drive_sim.faults.emcy_joint", f.emcy_joint),
        ("drive_sim.faults.warning_joint", f.warning_joint),
        ("drive_sim.faults.reject_mode_joint", f.reject_mode_joint),
        ("drive_sim.faults.not_a_drive_joint", f.not_a_drive_joint),
        ("drive_sim.faults.static_tpdo1_joint", f.static_tpdo1_joint),
        ("drive_sim.faults.late_joint", f.late_joint),
        (
            "drive_sim.faults.duplicate_node_joint",
            f.duplicate_node_joint,
        ),
        ("drive_sim.faults.boot_fault_joint", f.boot_fault_joint),
        ("drive_sim.faults.reboot_joint", f.reboot_joint),
        ("drive_sim.faults.ignore_joint", f.ignore_joint),
        ("drive_sim.faults.busy_joint", f.busy_joint),
        ("drive_sim.faults.slow_enable_joint", f.slow_enable_joint),
        ("drive_sim.faults.max_torque_joint", f.max_torque_joint),
        ("drive_sim.faults.polarity_joint", f.polarity_joint),
        ("drive_sim.faults.guarding_joint", f.guarding_joint),
        ("drive_sim.faults.rpm_joint", f.rpm_joint),
        ("drive_sim.faults.drive_gear_joint", f.drive_gear_joint),
        ("drive_sim.faults.brake_slip_joint", f.brake_slip_joint),
    ] {
        if let Some(j) = joint
            && (j == 0 || j > n)
        {
            c.fail(key, format!("must name a joint 1 to {n}, got {j}"));
        }
    }
    for (joint_key, joint, at_key, at) in [
        (
            "drive_sim.faults.silent_joint",
            f.silent_joint,
            "drive_sim.faults.silent_at_s",
            f.silent_at_s,
        ),
        (
            "drive_sim.faults.emcy_joint",
            f.emcy_joint,
            "drive_sim.faults.emcy_at_s",
            f.emcy_at_s,
        ),
        (
            "drive_sim.faults.reboot_joint",
            f.reboot_joint,
            "drive_sim.faults.reboot_at_s",
            f.reboot_at_s,
        ),
        (
            "drive_sim.faults.warning_joint",
            f.warning_joint,
            "drive_sim.faults.warning_at_s",
            f.warning_at_s,
        ),
        (
            "drive_sim.faults.ignore_joint",
            f.ignore_joint,
            "drive_sim.faults.ignore_at_s",
            f.ignore_at_s,
        ),
        (
            "drive_sim.faults.brake_slip_joint",
            f.brake_slip_joint,
            "drive_sim.faults.brake_slip_at_s",
            f.brake_slip_at_s,
        ),
    ] {
        match (joint, at) {
            (Some(_), None) => {
                c.fail(at_key, format!("missing: required with {joint_key}"));
            }
            (None, Some(_)) => {
                c.fail(joint_key, format!("missing: required with {at_key}"));
            }
            (_, Some(t)) => {
                c.in_range(at_key, t, 0.0, MAX_DURATION_S);
            }
            (None, None) => {}
        }
    }
    if f.swap_serials && n < 2 {
        c.fail(
            "drive_sim.faults.swap_serials",
            format!("needs two joints to swap, the cell has {n}"),
        );
    }
    if f.max_torque_joint.is_some() != f.max_torque_per_mille.is_some() {
        c.fail(
            "drive_sim.faults.max_torque_joint",
            "max_torque_joint and max_torque_per_mille go together",
        );
    }
    if f.drive_gear_joint.is_some() != f.drive_gear.is_some() {
        c.fail(
            "drive_sim.faults.drive_gear_joint",
            "drive_gear_joint and drive_gear go together",
        );
    }
    if f.drive_gear == Some(0) {
        c.fail("drive_sim.faults.drive_gear", "must be at least 1, got 0");
    }
    if f.polarity_joint.is_some() != (f.polarity != 0) {
        c.fail(
            "drive_sim.faults.polarity_joint",
            "polarity_joint and a nonzero polarity (bit 7 position, bit 6 velocity) go together",
        );
    }
    joint_and_amount(
        c,
        ("slow_enable_joint", f.slow_enable_joint),
        ("slow_enable_ms", f.slow_enable_ms),
        60_000.0,
    );
    if f.busy_joint.is_some() && f.busy_sdo_answers == 0 {
        c.fail(
            "drive_sim.faults.busy_sdo_answers",
            "missing: required with drive_sim.faults.busy_joint (how many SDO requests it answers busy)",
        );
    }
    if f.busy_joint.is_none() && f.busy_sdo_answers > 0 {
        c.fail(
            "drive_sim.faults.busy_joint",
            "missing: required with drive_sim.faults.busy_sdo_answers",
        );
    }
    if f.warning_joint.is_some() && f.warning_code.is_none() {
        c.fail(
            "drive_sim.faults.warning_code",
            "missing: required with drive_sim.faults.warning_joint (e.g. 0x4310, temperature)",
        );
    }
    if f.emcy_joint.is_some() && f.emcy_code.is_none() {
        c.fail(
            "drive_sim.faults.emcy_code",
            "missing: required with drive_sim.faults.emcy_joint (e.g. 0x2310, over-current)",
        );
    }
    c.in_range(
        "drive_sim.faults.tpdo_drop_fraction",
        f.tpdo_drop_fraction,
        0.0,
        1.0,
    );
    if let Some(rate) = f.noise_per_s {
        c.in_range("drive_sim.faults.noise_per_s", rate, 0.0, 100_000.0);
    }
    c.in_range(
        "drive_sim.faults.noise_from_s",
        f.noise_from_s,
        0.0,
        MAX_DURATION_S,
    );
    c.in_range(
        "drive_sim.faults.late_at_s",
        f.late_at_s,
        0.0,
        MAX_DURATION_S,
    );
    if f.boot_fault_joint.is_some() && f.boot_fault_code.is_none() {
        c.fail(
            "drive_sim.faults.boot_fault_code",
            "missing: required with drive_sim.faults.boot_fault_joint (e.g. 0x2310, over-current)",
        );
    }
    joint_and_amount(
        c,
        ("late_joint", f.late_joint),
        ("late_by_us", f.late_by_us),
        1e6,
    );
    if let Some(p) = f.pdos
        && !(1..=4).contains(&p)
    {
        c.fail("drive_sim.faults.pdos", format!("must be 1 to 4, got {p}"));
    }
    if f.static_tpdo1.is_some() && f.static_tpdo1_joint.is_none() {
        c.fail(
            "drive_sim.faults.static_tpdo1_joint",
            "missing: required with drive_sim.faults.static_tpdo1",
        );
    }
}

/// An offline run (`nerve sim`, `compare`, `sweep`) simulates a given length.
pub(crate) fn offline(cell: &CellConfig) -> Vec<Problem> {
    let mut c = Checker::default();
    if cell.timing.duration_s.is_none() {
        c.fail(
            "loop.duration_s",
            "missing: an offline run needs a length (a run until stopped is for the real-time service)",
        );
    }
    c.problems
}
