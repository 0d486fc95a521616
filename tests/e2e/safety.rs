//! Safe by default, as a live cell shows it: a start that holds the arm where it stands, a
//! loop that saturates stopped even inside its error bound, and an end at rest.

use nalgebra::DVector;
use nerve_ipc::{StateSample, TorqueSample};
use nerve_model::Manipulator;

use crate::harness::{
    Scratch, TOLERANT, assert_no_loop_allocations, cell, json, namespace, nerve, nerve_run,
    realtime_lock, recorded, text,
};

#[test]
fn an_approaching_cell_holds_the_arm_from_its_first_tick_in_realtime() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("approach");
    let ns = namespace("approach");
    let file = cell(
        &scratch,
        "approach",
        "paper-two-link-approach.toml",
        &format!("{TOLERANT}[loop]\nduration_s = 2.0\n"),
    );
    let out = scratch.path("run");
    let run = nerve_run(&scratch, &file, &ns, &out, &[]);
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    let summary = json(&out.join("summary.json"));
    // The bound (0.03 m) held from the first tick: the cell has no grace period.
    let cell = nerve_config::CellConfig::load(&file).unwrap();
    assert_eq!(cell.supervisor.grace_s, 0.0);
    assert!(summary["safe_stop"].is_null(), "{summary}");
    let worst = summary["tracking"]["max"].as_f64().unwrap();
    assert!(worst < 0.03, "{summary}");

    // The first torque holds the arm against gravity where it stands.
    let states = recorded(&out, |s: &StateSample| s.seq);
    let torques = recorded(&out, |t: &TorqueSample| t.seq);
    assert_eq!((states[0].seq, torques[0].seq), (0, 0));
    let robot = cell.plant_robot();
    let q0 = DVector::from_column_slice(&states[0].q[..2]);
    let mut g = DVector::zeros(2);
    robot.gravity(&q0, &mut g);
    for i in 0..2 {
        assert!(
            (torques[0].tau[i] - g[i]).abs() < 1.0,
            "joint {i}: {} N m at the first tick, gravity {} N m",
            torques[0].tau[i],
            g[i]
        );
    }

    // The approach's torques are the offline run's (whose peak crates/sim's scenarios check
    // against what the motion limits imply): exactly, unless a tick was missed.
    let mut motion = nerve_motion::Motion::new(&cell);
    let x0 = robot.end_effector(&q0);
    motion.start(0, &[x0[0], x0[1]], &[0.0, 0.0]);
    let end = (0..2000u64)
        .find(|&k| {
            motion.reference(k);
            motion.phase() == nerve_motion::Phase::Trajectory
        })
        .expect("the approach ends");
    let offline_dir = scratch.path("offline");
    let sim = nerve(
        &scratch.dir,
        &[
            "sim",
            file.to_str().unwrap(),
            "--out",
            offline_dir.to_str().unwrap(),
        ],
    );
    assert!(sim.status.success(), "{}", text(&sim.stderr));
    let csv = std::fs::read_to_string(offline_dir.join("timeseries.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (tau1, tau2) = (col("tau1"), col("tau2"));
    let offline: Vec<[f64; 2]> = csv
        .lines()
        .skip(1)
        .take(end as usize)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[tau1], v[tau2]]
        })
        .collect();
    let peak = |taus: &mut dyn Iterator<Item = [f64; 2]>| {
        taus.fold(0.0f64, |m, t| m.max(t[0].abs()).max(t[1].abs()))
    };
    let realtime_peak = peak(
        &mut torques
            .iter()
            .take_while(|t| t.seq < end)
            .map(|t| [t.tau[0], t.tau[1]]),
    );
    let offline_peak = peak(&mut offline.iter().copied());
    let plant = json(&out.join("plant-status.json"));
    if plant["deadline_misses"] == 0 {
        for t in torques.iter().take_while(|t| t.seq < end) {
            assert_eq!(
                [t.tau[0], t.tau[1]],
                offline[t.seq as usize],
                "tick {}",
                t.seq
            );
        }
    }
    assert!(
        realtime_peak <= offline_peak + 1.0,
        "{realtime_peak} N m in realtime, {offline_peak} offline"
    );
    assert_no_loop_allocations(&out);
}

#[test]
fn a_loop_at_its_torque_limit_is_stopped_inside_its_error_bound() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("saturated");
    let ns = namespace("saturated");
    // The paper cell at 250 Hz with one period of actuation delay never settles: bang-bang
    // at +-300 N m (no slew limit to soften it), its error inside a bound this wide.
    let file = cell(
        &scratch,
        "saturated",
        "paper-two-link.toml",
        &format!(
            "{TOLERANT}max_tracking_error = 1.0\n[loop]\nrate_hz = 250.0\nduration_s = 10.0\n\
             [plant.sim]\nactuation_delay_cycles = 1\n[robot]\ntorque_rate_limit = 1000.0\n"
        ),
    );
    let out = scratch.path("run");
    let run = nerve_run(&scratch, &file, &ns, &out, &[]);
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    let summary = json(&out.join("summary.json"));
    let stop = &summary["safe_stop"];
    assert_eq!(stop["reason"], "torque_saturated", "{summary}");
    // At the limit for supervisor.max_saturated_s (0.5 s: 125 ticks) in a row at the least.
    assert!(stop["seq"].as_u64().unwrap() >= 125, "{stop}");
    assert!(
        stop["detail"]
            .as_str()
            .unwrap()
            .contains("supervisor.max_saturated_s"),
        "{stop}"
    );
    assert!(summary["tracking"]["max"].as_f64().unwrap() < 1.0);
    assert!(text(&run.stdout).contains("SAFE STOP       torque_saturated"));
}
