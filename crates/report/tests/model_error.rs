//! The model-error metric: rms over the second half of the estimate's distance from the truth,
//! streaming and from a trace alike.

use nerve_report::metrics::{ModelErrorAccumulator, model_error};
use nerve_report::{Field, Trace};

#[test]
fn only_the_second_half_counts_and_norms_are_frobenius() {
    let mut acc = ModelErrorAccumulator::new(2.0);
    let truth_m = [2.0, 0.0, 0.0, 1.0];
    // First half: wildly wrong estimates that must not count.
    acc.push(
        0.5,
        [
            (&[99.0; 4], &truth_m),
            (&[99.0; 4], &[0.0; 4]),
            (&[99.0; 2], &[0.0; 2]),
        ],
    );
    // Second half: M off by 3 and 4 in two entries (Frobenius 5), then exact; C zero against a
    // truth of norm 2; G exact.
    acc.push(
        1.0,
        [
            (&[5.0, 4.0, 0.0, 1.0], &truth_m),
            (&[0.0; 4], &[2.0, 0.0, 0.0, 0.0]),
            (&[1.0, 2.0], &[1.0, 2.0]),
        ],
    );
    acc.push(
        1.5,
        [
            (&truth_m, &truth_m),
            (&[0.0; 4], &[0.0, 2.0, 0.0, 0.0]),
            (&[1.0, 2.0], &[1.0, 2.0]),
        ],
    );
    let m = acc.metrics().expect("two ticks in the second half");
    assert!((m.m_rms - (25.0f64 / 2.0).sqrt()).abs() < 1e-12, "{m:?}");
    assert!((m.m_true_rms - 5.0f64.sqrt()).abs() < 1e-12, "{m:?}");
    assert!((m.c_rms - 2.0).abs() < 1e-12 && (m.c_true_rms - 2.0).abs() < 1e-12);
    assert_eq!(m.g_rms, 0.0);
    let [_, c, g] = m.relative();
    assert_eq!(c, Some(1.0), "a zero estimate is 100 % off");
    assert_eq!(g, Some(0.0));
}

#[test]
fn a_run_that_ends_in_its_first_half_has_no_model_error() {
    let mut acc = ModelErrorAccumulator::new(10.0);
    acc.push(1.0, [(&[1.0], &[2.0]), (&[1.0], &[2.0]), (&[1.0], &[2.0])]);
    assert_eq!(acc.metrics(), None);
}

#[test]
fn the_trace_form_reads_the_estimate_and_truth_fields() {
    // One joint, space dimension 1: M_hat is 1 below the truth everywhere, C and G exact.
    let mut trace = Trace::with_capacity(1, 1, 2, 4);
    for k in 0..4 {
        let mut row = trace.push_row();
        row.set(Field::T, [k as f64]);
        row.set(Field::MHat, [2.0]);
        row.set(Field::MTrue, [3.0]);
        row.set(Field::CHat, [0.5]);
        row.set(Field::CTrue, [0.5]);
    }
    let m = model_error(&trace, 4.0).expect("ticks at t = 2 and 3");
    assert_eq!((m.m_rms, m.c_rms, m.g_rms), (1.0, 0.0, 0.0));
    assert_eq!((m.m_true_rms, m.c_true_rms, m.g_true_rms), (3.0, 0.5, 0.0));
    assert_eq!(m.relative()[2], None, "no G to compare against");
}

#[test]
fn summary_json_carries_the_model_error() {
    use nerve_report::Summary;
    use nerve_report::metrics::{ModelErrorMetrics, TorqueMetrics, TrackingMetrics};
    let summary = Summary {
        cell: "c".into(),
        mode: "offline".into(),
        rate_hz: 1000.0,
        duration_s: Some(1.0),
        cycles: 1000,
        controller: "rbf".into(),
        tracking: TrackingMetrics {
            space: "task".into(),
            rms: 0.1,
            rms_second_half: Some(0.01),
            max: 0.1,
            settle_s: None,
            settle_tolerance: 1e-3,
        },
        torque: TorqueMetrics {
            max_nm: vec![1.0],
            min_nm: vec![-1.0],
            chatter_nm: 0.1,
        },
        model_error: Some(ModelErrorMetrics {
            m_rms: 0.5,
            c_rms: 1.5,
            g_rms: 2.5,
            m_true_rms: 3.0,
            c_true_rms: 1.0,
            g_true_rms: 30.0,
        }),
        timing: None,
        deadline_misses: None,
        overruns: None,
        samples: None,
        plant_health: None,
        safe_stop: None,
        end: None,
        error: None,
    };
    let json: serde_json::Value = serde_json::from_str(&summary.to_json()).unwrap();
    assert_eq!(
        Summary::from_json(&summary.to_json()).unwrap(),
        summary,
        "reads back"
    );
    assert_eq!(json["model_error"]["c_rms"], 1.5);
    assert_eq!(json["model_error"]["g_true_rms"], 30.0);
}
