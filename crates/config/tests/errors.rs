//! Every class of config error ends with a message naming the key and the problem; every
//! shipped config loads.

use std::path::{Path, PathBuf};

use nerve_config::{CellConfig, ConfigError, Placement};

const PAPER: &str = include_str!("../../../configs/paper-two-link.toml");

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

/// The paper config with `from` replaced by `to` (which must occur).
fn edited(from: &str, to: &str) -> String {
    assert!(PAPER.contains(from), "the paper config has no {from:?}");
    PAPER.replacen(from, to, 1)
}

/// The problems of a config text, as `key: message` lines.
fn problems(text: &str) -> Vec<String> {
    match CellConfig::parse(text, "test") {
        Ok(_) => panic!("accepted an invalid config"),
        Err(problems) => problems
            .into_iter()
            .map(|p| format!("{}: {}", p.key, p.message))
            .collect(),
    }
}

fn assert_problem(text: &str, key: &str, words: &str) {
    let found = problems(text);
    assert!(
        found
            .iter()
            .any(|p| p.starts_with(&format!("{key}: ")) && p.contains(words)),
        "expected a problem at {key} mentioning {words:?}, got {found:#?}"
    );
}

#[test]
fn every_shipped_config_loads() {
    let mut count = 0;
    for entry in std::fs::read_dir(configs_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            count += 1;
        }
    }
    assert!(count >= 6, "found {count} configs");
}

#[test]
fn unknown_keys_are_named() {
    assert_problem(
        &edited("gravity = 10.0", "gravity = 10.0\ngravty = 9.0"),
        "robot.gravty",
        "unknown key `gravty`, expected one of",
    );
    assert_problem(
        &format!("{PAPER}\n[supervisr]\nx = 1\n"),
        "supervisr",
        "unknown key `supervisr`",
    );
    assert_problem(
        &edited("nodes = 7", "nodes = 7\nnode = 3"),
        "controller.rbf.node",
        "unknown key `node`",
    );
}

#[test]
fn wrong_types_are_named() {
    assert_problem(
        &edited("rate_hz = 1000.0", "rate_hz = \"fast\""),
        "loop.rate_hz",
        "invalid type",
    );
    assert_problem(
        &edited("nodes = 7", "nodes = 7.5"),
        "controller.rbf.nodes",
        "invalid type",
    );
    assert_problem(
        &edited("lambda = 15.0", "lambda = \"15\""),
        "controller.lambda",
        "a number or an array",
    );
    assert_problem(
        &edited("kind = \"rbf\"", "kind = \"neural\""),
        "controller.kind",
        "unknown variant",
    );
}

#[test]
fn missing_sections_and_keys_are_named() {
    let no_loop = PAPER.split("[loop]").next().unwrap();
    assert_problem(no_loop, "(top level)", "missing field `loop`");
    assert_problem(
        &edited("mass = [2.0, 1.0]", ""),
        "robot.mass",
        "missing: model = \"two_link\" needs one mass per link",
    );
    // Alone: with no links nothing else about the robot can be judged.
    assert_eq!(problems(&edited("mass = [2.0, 1.0]", "")).len(), 1);
    // The rbf section, required by kind = "rbf".
    let no_rbf = PAPER.replace("[controller.rbf]", "[unused]");
    assert!(
        problems(&no_rbf)
            .iter()
            .any(|p| p.contains("unknown key `unused`"))
    );
    let text = PAPER.split("[controller.rbf]").next().unwrap().to_owned()
        + "\n[trajectory]\nkind = \"circle\"\ncentre = [1.0, 1.0]\nradius = 0.1\nfrequency_hz = 1.0\n[loop]\nrate_hz = 1000.0\nduration_s = 1.0\n";
    assert_problem(&text, "controller.rbf", "missing");
    assert_problem(&edited("ks = 0.5", ""), "controller.ks", "missing");
}

#[test]
fn non_finite_values_are_refused() {
    assert_problem(
        &edited("gravity = 10.0", "gravity = nan"),
        "robot.gravity",
        "finite",
    );
    assert_problem(
        &edited("radius = 0.1", "radius = inf"),
        "trajectory.radius",
        "finite",
    );
    assert_problem(
        &edited("q0 = [0.0, 1.5707963267948966]", "q0 = [0.0, -inf]"),
        "robot.q0[1]",
        "finite",
    );
}

#[test]
fn out_of_range_values_are_refused() {
    assert_problem(
        &edited("mass = [2.0, 1.0]", "mass = [2.0, -1.0]"),
        "robot.mass[1]",
        "must be > 0",
    );
    assert_problem(
        &edited("nodes = 7", "nodes = 0"),
        "controller.rbf.nodes",
        "1 to 1000",
    );
    assert_problem(
        &edited("rate_hz = 1000.0", "rate_hz = 0.0"),
        "loop.rate_hz",
        "must be at least 1",
    );
    assert_problem(
        &edited("substeps = 4", "substeps = 0"),
        "plant.sim.substeps",
        "1 to 1000",
    );
    assert_problem(
        &edited("width = 10.0", "width = 0.0"),
        "controller.rbf.width",
        "must be > 0",
    );
    assert_problem(
        &edited("duration_s = 10.0", "duration_s = 0.0001"),
        "loop.duration_s",
        "shorter than one period",
    );
}

#[test]
fn joint_count_mismatches_are_refused() {
    assert_problem(
        &edited("length = [1.0, 1.0]", "length = [1.0, 1.0, 1.0]"),
        "robot.length",
        "has 3 values but",
    );
    assert_problem(
        &edited("lambda = 15.0", "lambda = [15.0, 15.0, 15.0]"),
        "controller.lambda",
        "has 3 values",
    );
    assert_problem(
        &edited(
            "model = \"two_link\"",
            "model = \"planar_chain\"\nmass = [1.0, 1.0, 1.0]",
        )
        .replace("mass = [2.0, 1.0]", ""),
        "controller.space",
        "two-joint arm",
    );
    let disturbance = "\n[[plant.sim.disturbance]]\njoint = 3\nkind = \"constant\"\nvalue = 1.0\n";
    assert_problem(
        &format!("{PAPER}{disturbance}"),
        "plant.sim.disturbance[0].joint",
        "1 to 2",
    );
}

#[test]
fn a_singular_initial_pose_is_refused_for_task_space_control() {
    assert_problem(
        &edited("q0 = [0.0, 1.5707963267948966]", "q0 = [0.3, 0.0]"),
        "robot.q0",
        "singular initial pose",
    );
    // Joint space has no Jacobian to invert: the same pose is fine there.
    let joint = edited("q0 = [0.0, 1.5707963267948966]", "q0 = [0.3, 0.0]")
        .replace("space = \"task\"", "space = \"joint\"")
        .replace("inputs = \"task\"", "inputs = \"joint\"")
        .replace("[0.2, 2.8]]", "[-2.8, 2.8]]")
        .replace("kind = \"circle\"\ncentre = [1.0, 1.0]        # m\nradius = 0.1               # m\nfrequency_hz = 1.0", "kind = \"joint_sine\"\noffset = 0.0\namplitude = 0.1\nfrequency_hz = 0.5");
    CellConfig::parse(&joint, "joint").unwrap_or_else(|p| panic!("{p:#?}"));
}

#[test]
fn keys_a_kind_does_not_use_are_refused() {
    assert_problem(
        &edited("ks = 0.5", "ks = 0.5\nkp = 3.0"),
        "controller.kp",
        "not used by controller kind = \"rbf\"",
    );
    assert_problem(
        &edited("radius = 0.1", "radius = 0.1\ngoal = [1.0, 1.0]"),
        "trajectory.goal",
        "not used",
    );
}

#[test]
fn all_problems_are_reported_at_once() {
    let text =
        edited("mass = [2.0, 1.0]", "mass = [-2.0, 1.0]").replace("radius = 0.1", "radius = -0.1");
    assert_eq!(problems(&text).len(), 2, "{:#?}", problems(&text));
}

#[test]
fn load_errors_name_the_file() {
    let dir = std::env::temp_dir().join(format!("nerve-config-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, edited("mass = [2.0, 1.0]", "mass = [2.0, 0.0]")).unwrap();
    let message = CellConfig::load(&bad).unwrap_err().to_string();
    assert_eq!(
        message,
        format!("{}: robot.mass[1]: must be > 0, got 0", bad.display())
    );

    let syntax = dir.join("syntax.toml");
    std::fs::write(&syntax, "[robot\nmass = 1").unwrap();
    let message = CellConfig::load(&syntax).unwrap_err().to_string();
    assert!(
        message.starts_with(&format!("{}: line 1: invalid TOML", syntax.display())),
        "{message}"
    );

    let missing = dir.join("nope.toml");
    assert!(matches!(
        CellConfig::load(&missing),
        Err(ConfigError::Read { .. })
    ));
    assert!(
        CellConfig::load(&missing)
            .unwrap_err()
            .to_string()
            .contains("nope.toml")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn extends_merges_tables_and_a_new_kind_replaces_its_table() {
    let robust =
        CellConfig::load(&configs_dir().join("paper-two-link-robust-computed-torque.toml"))
            .unwrap();
    assert_eq!(
        robust.controller.kind,
        nerve_config::ControllerKind::ComputedTorque
    );
    assert!(
        robust.controller.rbf.is_none(),
        "the rbf table must not leak into a computed-torque controller"
    );
    assert_eq!(robust.sim().payload.len(), 1);
    assert_eq!(robust.sim().disturbance.len(), 2);
    let layer = CellConfig::load(&configs_dir().join("paper-two-link-boundary.toml")).unwrap();
    assert_eq!(
        layer.controller.robust,
        nerve_config::RobustKind::BoundaryLayer
    );
    assert_eq!(
        layer.controller.rbf.as_ref().unwrap().nodes,
        7,
        "merged from the base"
    );
    assert_eq!(layer.name, "paper-two-link-boundary");

    let dir = std::env::temp_dir().join(format!("nerve-extends-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cycle = dir.join("cycle.toml");
    std::fs::write(&cycle, "extends = \"cycle.toml\"\n").unwrap();
    let message = CellConfig::load(&cycle).unwrap_err().to_string();
    assert!(message.contains("extends: more than 8 levels"), "{message}");
    let typo = dir.join("typo.toml");
    std::fs::write(
        &typo,
        format!(
            "extends = \"{}\"\n[loop]\nrate = 5.0\n",
            configs_dir().join("paper-two-link.toml").display()
        ),
    )
    .unwrap();
    let message = CellConfig::load(&typo).unwrap_err().to_string();
    assert!(
        message.contains("typo.toml: loop.rate: unknown key `rate`"),
        "{message}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_simulators_keys_moved_to_plant_sim_and_old_files_are_told_where() {
    let old = PAPER.replace("[plant.sim]\nsubsteps = 4", "substeps = 4\n[plant.sim]");
    assert_problem(&old, "plant.substeps", "live in [plant.sim]");
    let cell = CellConfig::parse(PAPER, "t").unwrap();
    assert_eq!(cell.sim().substeps, 4);
    assert_eq!(
        cell.sim().actuation_delay_cycles,
        0,
        "no delay unless asked for"
    );
}

#[test]
fn values_that_would_overflow_time_arithmetic_are_bounded() {
    // A rate beyond the clock's reach (a period of 0 ns), huge durations and timeouts.
    assert_problem(
        &edited("rate_hz = 1000.0", "rate_hz = 2e9"),
        "loop.rate_hz",
        "must be at most 100000",
    );
    assert_problem(
        &edited("duration_s = 10.0", "duration_s = 1e300"),
        "loop.duration_s",
        "must be at most",
    );
    // A key into the paper cell's own [supervisor] table.
    let supervisor = |line: &str| edited("[supervisor]\n", &format!("[supervisor]\n{line}\n"));
    let plant = |key: &str, v: &str| {
        PAPER.replace(
            "max_missed_cycles = 10",
            &format!("max_missed_cycles = 10\n{key} = {v}"),
        )
    };
    assert_problem(
        &plant("safe_stop_hold_s", "1e20"),
        "plant.safe_stop_hold_s",
        "at most 3600",
    );
    assert_problem(
        &plant("lockstep_timeout_s", "1e20"),
        "plant.lockstep_timeout_s",
        "at most",
    );
    assert_problem(
        &plant("miss_fade_s", "0.0"),
        "plant.miss_fade_s",
        "must be > 0",
    );
    // The paper cell runs at 1 kHz: the brake may be no faster than 4 ms.
    assert_problem(
        &plant("miss_damping_s", "0.003"),
        "plant.miss_damping_s",
        "must be at least 4 periods (0.004 s at 1000 Hz)",
    );
    assert_problem(
        &plant("max_missed_cycles", "0").replacen("max_missed_cycles = 10\n", "", 1),
        "plant.max_missed_cycles",
        "1 to",
    );
    assert_problem(
        &PAPER.replace(
            "duration_s = 10.0",
            "duration_s = 10.0\nstart_timeout_s = 1e19",
        ),
        "loop.start_timeout_s",
        "at most",
    );
    assert_problem(
        &edited(
            "heartbeat_timeout_ms = 250.0",
            "heartbeat_timeout_ms = 1e30",
        ),
        "supervisor.heartbeat_timeout_ms",
        "at most",
    );
    assert_problem(
        &supervisor("plant_timeout_ms = 0.5"),
        "supervisor.plant_timeout_ms",
        "at least two periods",
    );
    assert_problem(
        &supervisor("flight_recorder_s = 1e9"),
        "supervisor.flight_recorder_s",
        "at most",
    );
    // The supervisor divides by it: 0 crashed it before it was checked.
    assert_problem(
        &supervisor("record_telemetry_every = 0"),
        "supervisor.record_telemetry_every",
        "must be 1 (every tick) to 1000000, got 0",
    );
    assert_problem(
        &supervisor("recording_rotate_s = 0.0"),
        "supervisor.recording_rotate_s",
        "> 0",
    );
    assert_problem(
        &supervisor("recording_keep = 4000000000"),
        "supervisor.recording_keep",
        "at most 100000",
    );
    assert_problem(
        &format!("{PAPER}\n[faults]\nloop_stall_at_s = 1e300\n"),
        "faults.loop_stall_at_s",
        "at most",
    );
    assert_problem(
        &edited(
            "substeps = 4",
            "substeps = 4\nactuation_delay_cycles = 5000",
        ),
        "plant.sim.actuation_delay_cycles",
        "0 to 1000",
    );
}

#[test]
fn the_supervisor_cannot_wait_on_an_event() {
    assert_problem(
        &edited(
            "[loop.supervisor]\nwait = \"sleep\"",
            "[loop.supervisor]\nwait = \"event\"",
        ),
        "loop.supervisor.wait",
        "not available to the supervisor",
    );
}

#[test]
fn the_real_time_plant_needs_a_torque_limit() {
    let cell = CellConfig::parse(&edited("torque_limit = [300.0, 200.0]", ""), "t").unwrap();
    let problems = cell.realtime_plant_problems();
    assert_eq!(problems.len(), 1);
    assert_eq!(problems[0].key, "robot.torque_limit");
    assert!(problems[0].message.contains("required"), "{problems:?}");
    let paper = CellConfig::parse(PAPER, "t").unwrap();
    assert!(paper.realtime_plant_problems().is_empty());
}

#[test]
fn every_shipped_cell_has_a_torque_limit() {
    for entry in std::fs::read_dir(configs_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let cell = CellConfig::load(&path).unwrap();
            assert!(
                cell.realtime_plant_problems().is_empty(),
                "{}: {:?}",
                path.display(),
                cell.realtime_plant_problems()
            );
        }
    }
}

#[test]
fn overrides_are_validated_like_the_file() {
    let mut cell = CellConfig::parse(PAPER, "t").unwrap();
    cell.timing.duration_s = Some(1e12);
    cell.ipc.namespace = Some("no spaces".into());
    let problems = cell.revalidate().unwrap_err();
    let keys: Vec<&str> = problems.iter().map(|p| p.key.as_str()).collect();
    assert_eq!(keys, ["loop.duration_s", "ipc.namespace"], "{problems:?}");
}

#[test]
fn the_fingerprint_tells_cells_apart_by_what_the_loop_needs() {
    let paper = CellConfig::parse(PAPER, "paper").unwrap();
    let renamed = CellConfig::parse(PAPER, "other-name").unwrap();
    assert_eq!(paper.loop_fingerprint(), renamed.loop_fingerprint());
    let mut faster = paper.clone();
    faster.timing.rate_hz = 2000.0;
    let mut lockstep = paper.clone();
    lockstep.timing.mode = nerve_config::LoopMode::Lockstep;
    let three = CellConfig::load(&configs_dir().join("planar-three-link.toml")).unwrap();
    for other in [&faster, &lockstep, &three] {
        assert_ne!(paper.loop_fingerprint(), other.loop_fingerprint());
    }
}

// The [controller.rbf] keys beyond the paper: placement and inertia bounds.

const SIX_LINK: &str = include_str!("../../../configs/planar-six-link.toml");

/// `base` with `extra` lines added to its `[controller.rbf]` section.
fn with_rbf(base: &str, extra: &str) -> String {
    assert!(base.contains("[controller.rbf]\n"));
    base.replacen(
        "[controller.rbf]\n",
        &format!("[controller.rbf]\n{extra}\n"),
        1,
    )
}

#[test]
fn the_paper_cell_keeps_the_textbook_placement_and_no_bounds() {
    let cell = CellConfig::parse(PAPER, "paper").unwrap();
    let rbf = cell.controller.rbf.unwrap();
    assert_eq!(rbf.placement, Placement::Fixed);
    assert_eq!(rbf.width, Some(10.0));
    assert_eq!(rbf.inertia_bounds, None);
}

#[test]
fn auto_placement_and_inertia_bounds_are_accepted() {
    let text = with_rbf(
        PAPER,
        "placement = \"auto\"\nmargin = 0.1\nwidth_per_spacing = 2.0\ninertia_bounds = [0.5, 2.0]",
    );
    let rbf = CellConfig::parse(&text, "auto")
        .unwrap()
        .controller
        .rbf
        .unwrap();
    assert_eq!(rbf.placement, Placement::Auto);
    assert_eq!((rbf.margin, rbf.width_per_spacing), (Some(0.1), Some(2.0)));
    assert_eq!(rbf.inertia_bounds, Some([0.5, 2.0]));
    // Joint space with joint inputs: the reference is where the inputs are.
    CellConfig::parse(&with_rbf(SIX_LINK, "placement = \"auto\""), "six").unwrap();
}

#[test]
fn auto_placement_needs_the_inputs_in_the_reference_space() {
    let text = with_rbf(
        &PAPER.replace("inputs = \"task\"", "inputs = \"joint\""),
        "placement = \"auto\"",
    );
    assert_problem(&text, "controller.rbf.placement", "task space");
    assert_problem(
        &with_rbf(PAPER, "placement = \"everywhere\""),
        "controller.rbf.placement",
        "unknown variant",
    );
}

#[test]
fn auto_keys_are_checked_and_unused_with_fixed_placement() {
    assert_problem(
        &with_rbf(PAPER, "placement = \"auto\"\nmargin = -0.1"),
        "controller.rbf.margin",
        "must be >= 0",
    );
    assert_problem(
        &with_rbf(PAPER, "placement = \"auto\"\nwidth_per_spacing = 0.0"),
        "controller.rbf.width_per_spacing",
        "must be > 0",
    );
    assert_problem(
        &with_rbf(PAPER, "margin = 0.1"),
        "controller.rbf.margin",
        "not used with placement = \"fixed\"",
    );
}

#[test]
fn fixed_placement_needs_its_centres_and_width() {
    assert_problem(
        &PAPER.replace("width = 10.0", ""),
        "controller.rbf.width",
        "missing: required with placement = \"fixed\"",
    );
    assert_problem(
        &PAPER.replace("velocity_centres = [-1.5, 1.5]", ""),
        "controller.rbf.velocity_centres",
        "missing",
    );
    assert_problem(
        &PAPER.replace("width = 10.0", "width = 0.0"),
        "controller.rbf.width",
        "must be > 0",
    );
}

#[test]
fn inertia_bounds_must_be_positive_and_ordered() {
    assert_problem(
        &with_rbf(PAPER, "inertia_bounds = [2.0, 0.5]"),
        "controller.rbf.inertia_bounds",
        "needs lo < hi, got [2, 0.5]",
    );
    assert_problem(
        &with_rbf(PAPER, "inertia_bounds = [0.0, 2.0]"),
        "controller.rbf.inertia_bounds[0]",
        "must be > 0",
    );
    assert_problem(
        &with_rbf(PAPER, "inertia_bounds = [0.5]"),
        "controller.rbf.inertia_bounds",
        "invalid length 1",
    );
}

// CellConfig::load_with: a cell with keys overridden, as `nerve sweep` builds its variants.

fn override_of(key: &str, value: toml::Value) -> Vec<(String, toml::Value)> {
    vec![(key.to_owned(), value)]
}

#[test]
fn overrides_replace_keys_through_the_extends_chain() {
    let robust = configs_dir().join("paper-two-link-robust.toml");
    let cell = CellConfig::load_with(
        &robust,
        &[
            ("controller.k".to_owned(), toml::Value::Integer(12)),
            (
                "controller.rbf.placement".to_owned(),
                toml::Value::String("auto".into()),
            ),
        ],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(cell.name, "paper-two-link-robust");
    assert_eq!(cell.controller.k, Some(nerve_config::PerAxis::All(12.0)));
    assert_eq!(
        cell.controller.rbf.as_ref().unwrap().placement,
        Placement::Auto
    );
    // What the base file and the variant set is still there.
    assert_eq!(cell.sim().payload.len(), 1);
    assert_eq!(
        cell.controller.lambda,
        Some(nerve_config::PerAxis::All(15.0))
    );
    assert_eq!(
        CellConfig::load_with(&robust, &[]).unwrap(),
        CellConfig::load(&robust).unwrap()
    );
}

#[test]
fn bad_overrides_are_problems_of_the_file() {
    let paper = configs_dir().join("paper-two-link.toml");
    let problem = |key: &str, value: toml::Value| match CellConfig::load_with(
        &paper,
        &override_of(key, value),
    ) {
        Err(e @ ConfigError::Invalid { .. }) => e.to_string(),
        other => panic!("{key}: {other:?}"),
    };
    let file = paper.display().to_string();
    assert_eq!(
        problem("controller.k", toml::Value::Float(-2.0)),
        format!("{file}: controller.k[0]: must be >= 0, got -2")
    );
    assert!(
        problem("controller.gain", toml::Value::Float(1.0))
            .starts_with(&format!("{file}: controller.gain: unknown key `gain`"))
    );
    assert_eq!(
        problem("robot.mass.first", toml::Value::Float(1.0)),
        format!("{file}: robot.mass: is a value, not a section, so it has no keys")
    );
    assert!(
        problem("controller.rbf.nodes", toml::Value::String("many".into()))
            .contains("controller.rbf.nodes: invalid type: string \"many\"")
    );
}

#[test]
fn a_run_without_a_length_runs_until_stopped_and_only_offline_runs_need_one() {
    for text in [
        edited("duration_s = 10.0", "duration_s = \"until_stopped\""),
        edited("duration_s = 10.0", ""),
    ] {
        let cell = CellConfig::parse(&text, "t").unwrap_or_else(|p| panic!("{p:#?}"));
        assert_eq!(cell.timing.duration_s, None);
        assert_eq!(cell.timing.cycles(), None);
        assert_eq!(cell.timing.second_half_s(), f64::INFINITY);
        let offline = cell.offline_problems();
        assert_eq!(offline.len(), 1);
        assert_eq!(offline[0].key, "loop.duration_s");
    }
    assert_problem(
        &edited("duration_s = 10.0", "duration_s = \"forever\""),
        "loop.duration_s",
        "\"until_stopped\"",
    );
    assert!(
        CellConfig::parse(PAPER, "t")
            .unwrap()
            .offline_problems()
            .is_empty()
    );
}

#[test]
fn a_drive_cells_operation_enable_timeout_must_outlast_a_statusword_round_trip() {
    let path = configs_dir().join("paper-two-link-cia402.toml");
    let set = |v: i64| {
        vec![(
            "plant.cia402.operation_enable_ms".to_string(),
            toml::Value::Integer(v),
        )]
    };
    let cell = CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(cell.plant.cia402.as_ref().unwrap().operation_enable_ms, 200);
    assert!(CellConfig::load_with(&path, &set(3)).is_ok());
    let message = CellConfig::load_with(&path, &set(2))
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("plant.cia402.operation_enable_ms: must be at least three periods (3 ms)"),
        "{message}"
    );
}
