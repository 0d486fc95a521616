//! write_plots on synthetic traces and write_latency_plot on synthetic percentile curves: the
//! PNGs exist, have the right size and are not blank.
//!
//! Set NERVE_PLOT_CHECK_DIR to keep the figures (one subdirectory per test) for a look.

use std::f64::consts::TAU;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use nerve_report::plots::{LatencyCurve, PlotError, write_latency_plot, write_plots};
use nerve_report::{Field, Trace};

/// A fresh output directory; removed again by `finish` unless the figures are to be kept.
fn out_dir(test: &str) -> (PathBuf, bool) {
    if let Some(keep) = std::env::var_os("NERVE_PLOT_CHECK_DIR") {
        let dir = Path::new(&keep).join(test);
        let _ = fs::remove_dir_all(&dir);
        return (dir, true);
    }
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let unique = format!(
        "nerve-report-plots-{}-{test}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    );
    (std::env::temp_dir().join(unique), false)
}

fn finish((dir, keep): (PathBuf, bool)) {
    if !keep {
        fs::remove_dir_all(&dir).expect("remove the test's output directory");
    }
}

/// A trace tracking a circle (task space, m = 2) or a sinusoid per joint (joint space,
/// m = n) with an error decaying from 5 cm / 0.05 rad and estimates converging to the truth.
fn synthetic(joints: usize, dim: usize, rows: usize, dt: f64) -> Trace {
    let mut trace = Trace::with_capacity(joints, dim, 2, rows);
    let w = TAU / 5.0;
    for k in 0..rows {
        let t = k as f64 * dt;
        let decay = (-t / 0.8).exp();
        let phase = |i: usize| w * t + i as f64 * TAU / 4.0;
        let reference: Vec<f64> = (0..dim)
            .map(|i| 0.2 * phase(i).cos() + 0.8 / (i + 1) as f64)
            .collect();
        let ref_vel: Vec<f64> = (0..dim).map(|i| -0.2 * w * phase(i).sin()).collect();
        let e: Vec<f64> = (0..dim)
            .map(|i| 0.05 * decay * (3.0 * t + i as f64).cos())
            .collect();
        let pos: Vec<f64> = reference.iter().zip(&e).map(|(r, e)| r - e).collect();
        let vel: Vec<f64> = ref_vel.iter().zip(&e).map(|(v, e)| v + e / 0.8).collect();
        let e_norm = e.iter().map(|v| v * v).sum::<f64>().sqrt();
        let m_true: Vec<f64> = (0..dim * dim)
            .map(|i| {
                if i % (dim + 1) == 0 {
                    2.0 + (w * t).cos()
                } else {
                    0.3
                }
            })
            .collect();
        let c_true: Vec<f64> = (0..dim * dim)
            .map(|i| 0.5 * (w * t + i as f64).sin())
            .collect();
        let g_true: Vec<f64> = (0..dim)
            .map(|i| 9.81 * (1.0 + 0.1 * phase(i).cos()))
            .collect();
        let converge = |truth: &[f64]| truth.iter().map(|v| v * (1.0 - decay)).collect::<Vec<_>>();

        let mut row = trace.push_row();
        row.set(Field::T, [t]);
        row.set(Field::Q, (0..joints).map(|j| 0.5 * phase(j).sin()));
        row.set(Field::Dq, (0..joints).map(|j| 0.5 * w * phase(j).cos()));
        row.set(Field::X, [pos[0], pos.get(1).copied().unwrap_or(0.0)]);
        row.set(Field::Ref, reference.iter().copied());
        row.set(Field::Pos, pos);
        row.set(Field::RefVel, ref_vel);
        row.set(Field::Vel, vel);
        row.set(Field::E, e);
        // The last rows track exactly: the log plot must cope with zeros.
        row.set(Field::ENorm, [if k + 10 >= rows { 0.0 } else { e_norm }]);
        row.set(
            Field::Tau,
            (0..joints)
                .map(|j| 10.0 * (1.0 - j as f64 * 0.3) * (w * t + j as f64).sin() + 20.0 * decay),
        );
        row.set(Field::MHat, converge(&m_true));
        row.set(Field::CHat, converge(&c_true));
        row.set(Field::GHat, converge(&g_true));
        row.set(Field::MTrue, m_true);
        row.set(Field::CTrue, c_true);
        row.set(Field::GTrue, g_true);
        row.set(
            Field::WeightNorm,
            [1.0 - decay, 0.5 * (1.0 - decay), 2.0 * (1.0 - decay)],
        );
    }
    trace
}

/// Checks a written figure: a PNG of `size` pixels with real content.
fn assert_png(path: &Path, size: (u32, u32)) {
    // A flat 1600 x 1200 image compresses to a few KB; text and lines take far more.
    assert_png_of_at_least(path, size, 30_000);
}

fn assert_png_of_at_least(path: &Path, size: (u32, u32), min_bytes: usize) {
    let bytes = fs::read(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    assert_eq!((be(16), be(20)), size, "pixel size of {}", path.display());
    assert!(
        bytes.len() > min_bytes,
        "{} is only {} bytes: blank?",
        path.display(),
        bytes.len()
    );
}

fn check_figures(paths: &[PathBuf], dir: &Path) {
    let names: Vec<_> = paths
        .iter()
        .map(|p| p.strip_prefix(dir).unwrap().to_str().unwrap())
        .collect();
    assert_eq!(names, ["tracking.png", "error.png", "estimates.png"]);
    assert_png(&paths[0], (1600, 1200));
    assert_png(&paths[1], (1600, 800));
    assert_png(&paths[2], (1600, 1200));
}

#[test]
fn task_space_figures() {
    let out = out_dir("task");
    let trace = synthetic(2, 2, 2000, 0.005);
    let paths = write_plots(&trace, "task", "Synthetic circle, task space", &out.0).unwrap();
    check_figures(&paths, &out.0);
    finish(out);
}

#[test]
fn joint_space_figures() {
    let out = out_dir("joint");
    let trace = synthetic(3, 3, 2000, 0.005);
    let paths = write_plots(&trace, "joint", "Synthetic three-link, joint space", &out.0).unwrap();
    check_figures(&paths, &out.0);
    finish(out);
}

#[test]
fn a_long_trace_is_reduced_before_it_is_drawn() {
    // Every line is reduced to a few thousand points before drawing, so the work hardly grows
    // with the run. Not an absolute time (this machine's timing is not to be trusted) but a
    // ratio: ten times the rows must not take anywhere near ten times as long, in the better
    // of two attempts each (drawing every point, it takes over ten times as long).
    let best = |rows: usize| {
        (0..2)
            .map(|_| {
                let out = out_dir("long");
                let trace = synthetic(2, 2, rows, 0.001);
                let start = Instant::now();
                let paths = write_plots(&trace, "task", "long", &out.0).unwrap();
                let took = start.elapsed();
                check_figures(&paths, &out.0);
                finish(out);
                took
            })
            .min()
            .unwrap()
    };
    let (short, long) = (best(20_000), best(200_000));
    eprintln!("write_plots: 20 000 rows {short:?}, 200 000 rows {long:?}");
    assert!(
        long < short * 4,
        "drawing grows with the rows: {short:?} for 20 000, {long:?} for 200 000"
    );
}

#[test]
fn empty_trace_is_an_error() {
    let (dir, _) = out_dir("empty");
    let err = write_plots(&Trace::with_capacity(2, 2, 2, 0), "task", "empty", &dir).unwrap_err();
    assert!(matches!(err, PlotError::EmptyTrace), "{err:?}");
    assert_eq!(err.to_string(), "cannot plot an empty trace (0 rows)");
    assert!(!dir.exists(), "nothing is written for an empty trace");
}

#[test]
fn bad_arguments_are_errors() {
    let trace = synthetic(2, 2, 10, 0.01);
    let (dir, _) = out_dir("bad");
    let err = write_plots(&trace, "cartesian", "bad", &dir).unwrap_err();
    assert!(matches!(err, PlotError::UnknownSpace(_)), "{err:?}");
    assert!(err.to_string().contains("\"cartesian\""), "{err}");

    let three = synthetic(3, 3, 10, 0.01);
    assert!(matches!(
        write_plots(&three, "task", "bad", &dir),
        Err(PlotError::TaskDim(3))
    ));
    assert!(!dir.exists());
}

#[test]
fn unwritable_directory_names_the_path() {
    // A regular file where the directory should be.
    let (dir, _) = out_dir("unwritable");
    fs::create_dir_all(dir.parent().unwrap()).unwrap();
    fs::write(&dir, b"not a directory").unwrap();
    let err = write_plots(&synthetic(2, 2, 10, 0.01), "task", "x", &dir).unwrap_err();
    fs::remove_file(&dir).unwrap();
    assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains(&*dir.to_string_lossy()), "{err}");
}

/// A percentile distribution at HdrHistogram's ticks (5 per halving of the distance to 100%)
/// up to 99.99%, then the max at 100%: `median_ns` up to 90%, rising to `max_ns`.
fn synthetic_curve(median_ns: u64, max_ns: u64) -> Vec<(f64, u64)> {
    let mut points: Vec<(f64, u64)> = (0..70)
        .map(|k| {
            let p = 100.0 * (1.0 - 0.5f64.powf(f64::from(k) / 5.0));
            // 1/(1 - p) from 1 to 10^4, as a 0..1 fraction of the log axis.
            let tail = ((1.0 / (1.0 - p / 100.0)).log10() / 4.0).min(1.0);
            let value = median_ns as f64 * (max_ns as f64 / median_ns as f64).powf(tail.powi(3));
            (p, value as u64)
        })
        .collect();
    points.push((100.0, max_ns));
    points
}

#[test]
fn latency_figure() {
    let out = out_dir("latency");
    let wake = synthetic_curve(8_000, 180_000);
    let mut compute = synthetic_curve(1_500, 40_000);
    compute[0].1 = 0; // a 0 ns minimum must still be drawable on the log axis
    let curves = [
        LatencyCurve {
            name: "wake_latency",
            points: &wake,
        },
        LatencyCurve {
            name: "never_measured",
            points: &[],
        },
        LatencyCurve {
            name: "controller_compute",
            points: &compute,
        },
    ];
    let path = write_latency_plot(&curves, "Synthetic real-time run", &out.0).unwrap();
    assert_eq!(path, out.0.join("latency.png"));
    assert_png_of_at_least(&path, (1600, 800), 20_000);
    finish(out);
}

#[test]
fn latency_figure_of_only_empty_curves_is_an_error() {
    let (dir, _) = out_dir("latency-empty");
    let empty = [LatencyCurve {
        name: "wake_latency",
        points: &[],
    }];
    for curves in [&empty[..], &[]] {
        let err = write_latency_plot(curves, "empty", &dir).unwrap_err();
        assert!(matches!(err, PlotError::NoLatencyData), "{err:?}");
        assert_eq!(err.to_string(), "no latency curve has any points to plot");
    }
    assert!(!dir.exists(), "nothing is written without data");
}

#[test]
fn heat_map_of_a_sweep_grid() {
    use nerve_report::plots::{HeatMap, write_heatmap};
    let out = out_dir("heatmap");
    fs::create_dir_all(&out.0).unwrap();
    let (x, y) = (
        ["5".to_owned(), "10".to_owned(), "15".to_owned()],
        ["10".to_owned(), "20".to_owned()],
    );
    // Six cells spanning two decades, one diverged run.
    let values = [
        Some(7e-4),
        Some(5.6e-4),
        None,
        Some(4.2e-4),
        Some(3.3e-5),
        Some(2.4e-6),
    ];
    let map = HeatMap {
        x_label: "controller.lambda",
        x_values: &x,
        y_label: "controller.k",
        y_values: &y,
        values: &values,
        metric: "rms, 2nd half (m)",
    };
    let path = write_heatmap(&map, "sweep", &out.0.join("heatmap.png")).unwrap();
    assert_png_of_at_least(&path, (900, 600), 15_000);

    let short = HeatMap {
        values: &values[..5],
        ..map
    };
    let err = write_heatmap(&short, "sweep", &out.0.join("bad.png")).unwrap_err();
    assert!(
        matches!(err, PlotError::HeatMapShape { got: 5, .. }),
        "{err}"
    );
    assert!(!out.0.join("bad.png").exists());
    finish(out);
}
