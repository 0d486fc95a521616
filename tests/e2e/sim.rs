//! `nerve sim`: the offline run and its run directory.

use crate::harness::{Scratch, config, nerve, text};

fn summary(dir: &std::path::Path) -> serde_json::Value {
    let json = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&json).expect("summary.json is JSON")
}

#[test]
fn sim_of_the_paper_cell_leaves_a_complete_run_directory() {
    let scratch = Scratch::new("sim-paper");
    let out = scratch.path("run");
    let cell = config("paper-two-link.toml");
    let result = nerve(
        &scratch.dir,
        &[
            "sim",
            cell.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(result.status.success(), "stderr: {}", text(&result.stderr));
    let stdout = text(&result.stdout);
    assert!(
        stdout.contains("paper-two-link (rbf, task space, offline)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("tracking error") && stdout.contains("torque joint 2"),
        "{stdout}"
    );

    let s = summary(&out);
    assert_eq!(s["cell"], "paper-two-link");
    assert_eq!(s["mode"], "offline");
    assert_eq!(s["rate_hz"], 1000.0);
    assert_eq!(s["duration_s"], 10.0);
    assert_eq!(s["cycles"], 10000);
    assert_eq!(s["tracking"]["space"], "task");
    assert!(s["tracking"]["rms_second_half"].as_f64().unwrap() < 1e-3);
    assert!(s["tracking"]["settle_s"].as_f64().unwrap() > 0.0);
    assert_eq!(s["torque"]["max_nm"].as_array().unwrap().len(), 2);
    assert!(s["torque"]["chatter_nm"].as_f64().unwrap() > 0.0);
    assert!(s["safe_stop"].is_null());
    assert!(s.get("timing").is_none(), "no clock offline");

    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    for column in [
        "t", "q1", "dq2", "x1", "ref1", "e_norm", "tau1", "m_hat12", "c_hat21", "g_hat2",
        "m_true11",
    ] {
        assert!(
            header.split(',').any(|c| c == column),
            "no column {column} in {header}"
        );
    }
    // The duration's ticks, and the run's end after them: the arm brought to rest.
    let end = &s["end"];
    assert_eq!(end["began_s"], 10.0, "{s}");
    let at_rest = end["at_rest_s"].as_f64().expect("at rest");
    assert!(at_rest > 10.0 && at_rest < 15.0, "{s}");
    assert_eq!(lines.count(), (at_rest * 1000.0).round() as usize);
    assert!(stdout.contains("end             at rest"), "{stdout}");
    for png in ["tracking.png", "error.png", "estimates.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{png} is not a PNG");
    }
    assert_eq!(
        std::fs::read(out.join("cell.toml")).unwrap(),
        std::fs::read(&cell).unwrap()
    );
}

#[test]
fn sim_without_out_writes_under_the_runs_directory() {
    let scratch = Scratch::new("sim-default-dir");
    let cell = config("paper-two-link-boundary.toml");
    let result = nerve(&scratch.dir, &["sim", cell.to_str().unwrap(), "--no-plots"]);
    assert!(result.status.success(), "stderr: {}", text(&result.stderr));
    let runs: Vec<_> = std::fs::read_dir(scratch.path("runs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(runs.len(), 1);
    let name = runs[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with("paper-two-link-boundary-20"), "{name}");
    assert_eq!(summary(&runs[0])["tracking"]["space"], "task");
}

#[test]
fn a_bad_config_fails_with_file_key_and_problem() {
    let scratch = Scratch::new("sim-bad-config");
    let bad = scratch.path("bad.toml");
    let paper = std::fs::read_to_string(config("paper-two-link.toml")).unwrap();
    std::fs::write(
        &bad,
        paper
            .replace("nodes = 7", "nodes = 0")
            .replace("mass = [2.0, 1.0]", "mass = [2.0, -1.0]"),
    )
    .unwrap();
    let result = nerve(&scratch.dir, &["sim", bad.to_str().unwrap()]);
    assert_eq!(result.status.code(), Some(1));
    let stderr = text(&result.stderr);
    assert!(
        stderr.contains(&format!(
            "{}: robot.mass[1]: must be > 0, got -1",
            bad.display()
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!(
            "{}: controller.rbf.nodes: must be 1 to 1000, got 0",
            bad.display()
        )),
        "{stderr}"
    );
    assert!(
        !scratch.path("runs").exists(),
        "no run directory for a refused config"
    );

    let missing = nerve(&scratch.dir, &["sim", "no-such-cell.toml"]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(text(&missing.stderr).contains("no-such-cell.toml: cannot read the cell config"));
}

#[test]
fn an_unstable_cell_ends_with_an_error_and_still_leaves_its_data() {
    let scratch = Scratch::new("sim-unstable");
    let cell = scratch.path("unstable.toml");
    std::fs::write(
        &cell,
        // No torque limit or slew to speak of: they would keep even this loop bounded.
        format!("extends = \"{}\"\n[robot]\ntorque_limit = 1e300\ntorque_rate_limit = 1e300\n[controller]\nkind = \"pd\"\nspace = \"task\"\nkp = 450.0\nkd = 1e6\n", config("paper-two-link.toml").display()),
    )
    .unwrap();
    let out = scratch.path("run");
    let result = nerve(
        &scratch.dir,
        &[
            "sim",
            cell.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--no-plots",
        ],
    );
    assert_eq!(result.status.code(), Some(1));
    assert!(
        text(&result.stderr).contains("the run stopped early"),
        "{}",
        text(&result.stderr)
    );
    let s = summary(&out);
    assert!(s["error"].as_str().unwrap().contains("non-finite"), "{s}");
    assert!(s["cycles"].as_u64().unwrap() < 10000);
}

#[test]
fn compare_prints_one_markdown_row_per_cell() {
    let scratch = Scratch::new("compare");
    let cells = [
        config("paper-two-link.toml"),
        config("paper-two-link-pd.toml"),
    ];
    let args: Vec<&str> = std::iter::once("compare")
        .chain(cells.iter().map(|c| c.to_str().unwrap()))
        .collect();
    let result = nerve(&scratch.dir, &args);
    assert!(result.status.success(), "stderr: {}", text(&result.stderr));
    let stdout = text(&result.stdout);
    let rows: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("| paper"))
        .collect();
    assert_eq!(rows.len(), 2, "{stdout}");
    assert!(
        rows[0].starts_with("| paper-two-link | rbf |")
            && rows[1].starts_with("| paper-two-link-pd | pd |")
    );
    assert!(
        std::fs::read_dir(&scratch.dir).unwrap().next().is_none(),
        "compare writes nothing"
    );
}

/// The UR5e and Panda cells (URDF arms: their makers' kinematics and inertials; the
/// Panda's joint friction) offline: the paper's RBF law, PD plus gravity and computed
/// torque each track the UR5e's pick-and-place cycle and the Panda's joint sines, never over the URDF's effort limits (the cell's
/// default torque limit), the tip's position in three columns.
#[test]
fn the_urdf_cells_track_within_the_urdfs_effort_limits() {
    let scratch = Scratch::new("sim-urdf");
    let ur5e = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0];
    let panda = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
    // Second-half rms bounds, rad, over what each measured (UR5e 2.2e-5, 8.8e-3, 1.8e-3;
    // Panda 4.7e-3, 3.6e-2, 7.6e-3).
    for (cell, bound, effort) in [
        ("ur5e-joint-computed-torque.toml", 1e-3, &ur5e[..]),
        ("ur5e-joint-pd-gravity.toml", 2e-2, &ur5e),
        ("ur5e-joint.toml", 5e-3, &ur5e),
        ("panda-joint-computed-torque.toml", 1e-2, &panda),
        ("panda-joint-pd-gravity.toml", 5e-2, &panda),
        ("panda-joint.toml", 1e-2, &panda),
    ] {
        let out = scratch.path(cell);
        let result = nerve(
            &scratch.dir,
            &[
                "sim",
                config(cell).to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--no-plots",
            ],
        );
        assert!(result.status.success(), "{cell}: {}", text(&result.stderr));
        let s = summary(&out);
        let rms = s["tracking"]["rms_second_half"].as_f64().unwrap();
        assert!(rms < bound, "{cell}: second half {rms}");
        assert!(s["safe_stop"].is_null(), "{cell}: {s}");
        for (j, limit) in effort.iter().enumerate() {
            let (hi, lo) = (
                s["torque"]["max_nm"][j].as_f64().unwrap(),
                s["torque"]["min_nm"][j].as_f64().unwrap(),
            );
            assert!(
                hi <= *limit && lo >= -limit,
                "{cell}: joint {} {lo}..{hi} N m",
                j + 1
            );
        }
        let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
        let header = csv.lines().next().unwrap();
        assert!(header.contains(",x1,x2,x3,ref1,"), "{header}");
    }
}
