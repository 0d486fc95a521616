//! `nerve sweep`: a grid of variants of a cell run offline, tabulated, sorted, written.

use crate::harness::{Scratch, config, nerve, text};

/// The data rows of a markdown table on stdout (not the header or the separator).
fn table_rows(stdout: &str) -> Vec<Vec<String>> {
    stdout
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| controller."))
        .map(|l| {
            l.trim_matches('|')
                .split(" | ")
                .map(|c| c.trim().to_owned())
                .collect()
        })
        .collect()
}

#[test]
fn a_three_by_three_grid_is_run_sorted_and_written() {
    let scratch = Scratch::new("sweep-grid");
    let out = scratch.path("sweep");
    let cell = config("paper-two-link.toml");
    let result = nerve(
        &scratch.dir,
        &[
            "sweep",
            cell.to_str().unwrap(),
            "--set",
            "controller.k=10,20,30",
            "--set",
            "controller.lambda=5,10,15",
            "--sort",
            "rms-second-half",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(result.status.success(), "stderr: {}", text(&result.stderr));
    let stdout = text(&result.stdout);
    assert!(
        stdout.starts_with("| controller.k | controller.lambda | rms | rms, 2nd half |"),
        "{stdout}"
    );
    let rows = table_rows(&stdout);
    assert_eq!(rows.len(), 9, "{stdout}");
    let mut grid: Vec<(String, String)> =
        rows.iter().map(|r| (r[0].clone(), r[1].clone())).collect();
    grid.sort();
    grid.dedup();
    assert_eq!(grid.len(), 9, "every combination once: {stdout}");
    // The paper's gains (K = 30, Lambda = 15) give the paper cell's row.
    let paper = rows.iter().find(|r| r[0] == "30" && r[1] == "15").unwrap();
    assert_eq!(paper[3], "2.43e-4 m", "{paper:?}");

    // sweep.csv: the same rows in the same order, sorted by rms_second_half.
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (k, lambda, rms2) = (
        column("controller.k"),
        column("controller.lambda"),
        column("rms_second_half"),
    );
    assert!(header.contains(&"m_rms") && header.contains(&"torque_max_nm2"));
    let records: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(records.len(), 9);
    let errors: Vec<f64> = records.iter().map(|r| r[rms2].parse().unwrap()).collect();
    assert!(
        errors.windows(2).all(|w| w[0] <= w[1]),
        "not sorted: {errors:?}"
    );
    for (record, row) in records.iter().zip(&rows) {
        assert_eq!(
            (record[k], record[lambda]),
            (row[0].as_str(), row[1].as_str())
        );
    }

    let png = std::fs::read(out.join("heatmap.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "heatmap.png is not a PNG");
    // stderr is a pipe here: plain progress lines, one per run, then the summary line.
    let stderr = text(&result.stderr);
    assert_eq!(stderr.matches("sweep ").count(), 9, "{stderr}");
    assert!(stderr.contains("9 runs on"), "{stderr}");
}

#[test]
fn a_sweep_sorts_by_the_chosen_metric_and_one_key_draws_no_heat_map() {
    let scratch = Scratch::new("sweep-sort");
    let out = scratch.path("sweep");
    let cell = config("paper-two-link-boundary.toml");
    let result = nerve(
        &scratch.dir,
        &[
            "sweep",
            cell.to_str().unwrap(),
            "--set",
            "controller.phi=0.001,0.01,0.1",
            "--sort",
            "chatter",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(result.status.success(), "stderr: {}", text(&result.stderr));
    let rows = table_rows(&text(&result.stdout));
    assert_eq!(rows.len(), 3);
    // The key, rms, 2nd half, settled, torques, then chatter; the widest layer chatters least.
    let chatter: Vec<f64> = rows.iter().map(|r| r[5].parse().unwrap()).collect();
    assert!(chatter.windows(2).all(|w| w[0] <= w[1]), "{chatter:?}");
    assert_eq!(rows[0][0], "0.1");
    assert!(out.join("sweep.csv").exists() && !out.join("heatmap.png").exists());
}

#[test]
fn bad_keys_and_values_are_refused_like_a_config() {
    let scratch = Scratch::new("sweep-bad");
    let cell = config("paper-two-link.toml");
    let path = cell.to_str().unwrap();
    let refused = |set: &str, expected: &str| {
        let result = nerve(&scratch.dir, &["sweep", path, "--set", set]);
        assert_eq!(result.status.code(), Some(1), "{set}");
        let stderr = text(&result.stderr);
        assert!(
            stderr.contains(&format!("{path}: {expected}")),
            "{set}: {stderr}"
        );
    };
    refused("controller.kk=1,2", "controller.kk: unknown key `kk`");
    refused(
        "controller.k=-1,30",
        "controller.k[0]: must be >= 0, got -1",
    );
    refused(
        "controller.rbf.nodes=7.5",
        "controller.rbf.nodes: invalid type: floating point `7.5`",
    );
    refused("controller.k", "--set controller.k: expected KEY=VALUE");
    assert!(
        std::fs::read_dir(&scratch.dir).unwrap().next().is_none(),
        "a refused sweep writes nothing"
    );
}
