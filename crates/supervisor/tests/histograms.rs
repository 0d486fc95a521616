//! TimingHistograms percentiles, percentile curves and saturation, and IntervalLogs files read back with
//! hdrhistogram's own log parser and deserializer.

use std::fs;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use nerve_supervisor::histograms::{IntervalLogs, TimingHistograms};

const NAMES: [&str; 4] = [
    "wake_latency",
    "cycle_period",
    "roundtrip",
    "controller_compute",
];

/// A fresh, empty directory under the system temp dir; the caller removes it.
fn temp_dir(test: &str) -> PathBuf {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "nerve-supervisor-histograms-{}-{test}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// HdrHistogram with 3 significant digits reports a bucket's highest equivalent value, which is
/// at most 1 part in 1000 above the true value (and never below it).
#[track_caller]
fn assert_close(got: u64, want: u64) {
    assert!(
        got >= want && got - want <= want / 1000,
        "got {got}, want {want} within HdrHistogram's 0.1%"
    );
}

#[test]
fn uniform_values_give_their_percentiles() {
    let mut h = TimingHistograms::new(&NAMES);
    for v in 1..=10_000u64 {
        h.record(1, v);
    }
    let summary = h.summary();
    let s = &summary["cycle_period"];
    assert_eq!(s.count, 10_000);
    assert_close(s.p50_ns, 5_000);
    assert_close(s.p90_ns, 9_000);
    assert_close(s.p99_ns, 9_900);
    assert_close(s.p999_ns, 9_990);
    assert_close(s.max_ns, 10_000);
    assert_eq!(h.saturated(1), 0);
}

#[test]
fn a_rare_tail_shows_only_in_the_high_percentiles() {
    let mut h = TimingHistograms::new(&NAMES);
    // 99.5% of cycles at 50 µs, 0.5% at 2 ms: p99 is still 50 µs, p99.9 is the tail.
    for i in 0..100_000u64 {
        h.record(0, if i % 200 == 0 { 2_000_000 } else { 50_000 });
    }
    let s = &h.summary()["wake_latency"];
    assert_eq!(s.count, 100_000);
    assert_close(s.p50_ns, 50_000);
    assert_close(s.p90_ns, 50_000);
    assert_close(s.p99_ns, 50_000);
    assert_close(s.p999_ns, 2_000_000);
    assert_close(s.max_ns, 2_000_000);
}

#[test]
fn summary_has_every_name_and_empty_ones_are_zero() {
    let mut h = TimingHistograms::new(&NAMES);
    assert_eq!(h.names(), NAMES);
    h.record(3, 1_234);
    let summary = h.summary();
    assert_eq!(
        summary.keys().map(String::as_str).collect::<Vec<_>>(),
        [
            "controller_compute",
            "cycle_period",
            "roundtrip",
            "wake_latency"
        ]
    );
    let empty = &summary["roundtrip"];
    assert_eq!(
        (empty.count, empty.p50_ns, empty.p999_ns, empty.max_ns),
        (0, 0, 0, 0)
    );
    let one = &summary["controller_compute"];
    assert_eq!(one.count, 1);
    assert_close(one.p50_ns, 1_234);
    assert_close(one.max_ns, 1_234);
}

#[test]
fn values_above_ten_seconds_are_clamped_and_counted() {
    let mut h = TimingHistograms::new(&NAMES);
    h.record(2, 1_000);
    h.record(2, 10_000_000_000); // exactly the top of the range: not saturated
    h.record(2, 10_000_000_001);
    h.record(2, 3_600_000_000_000);
    h.record(2, u64::MAX);
    h.record(2, 0); // below the lowest discernible value, still counted
    assert_eq!(h.saturated(2), 3);
    assert_eq!(h.saturated(0), 0);

    let s = &h.summary()["roundtrip"];
    assert_eq!(s.count, 6, "clamped values are still counted");
    assert_close(s.max_ns, 10_000_000_000);
    assert_close(s.p50_ns, 10_000_000_000);
}

#[test]
fn an_index_out_of_range_is_ignored() {
    let mut h = TimingHistograms::new(&NAMES);
    h.record(NAMES.len(), 1_000);
    h.record(usize::MAX, u64::MAX);
    assert_eq!(h.saturated(usize::MAX), 0);
    assert!(h.summary().values().all(|s| s.count == 0));
}

#[test]
fn percentile_curve_of_uniform_values() {
    let mut h = TimingHistograms::new(&NAMES);
    for v in 1..=1000u64 {
        h.record(0, v);
    }
    let curve = h.percentile_curve(0);
    // 5 ticks per half distance: 0, 10, ..., 50, 55, ... until 1000 values run out, then 100.
    assert!(curve.len() > 30, "{curve:?}");
    assert_eq!(curve[0], (0.0, 1), "starts at percentile 0 with the min");
    assert!((curve[1].0 - 10.0).abs() < 1e-9, "{curve:?}");
    assert_eq!(*curve.last().unwrap(), (100.0, 1000), "ends at the max");
    assert!(
        curve
            .windows(2)
            .all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1),
        "percentiles increase, values do not decrease: {curve:?}"
    );
    assert!(curve.iter().all(|&(p, _)| (0.0..=100.0).contains(&p)));

    // Values below 2048 are exact with 3 significant digits, so each tick's value is the
    // smallest v with v/1000 at or above the tick: about 10·p. (The ticks are sums of
    // fractions, so 75% may come out as 75.00000000000003 and give 751.)
    for &(p, v) in &curve {
        let want = (p * 10.0).ceil().max(1.0);
        assert!((v as f64 - want).abs() <= 1.0, "({p}, {v})");
    }
    let p50 = curve.iter().find(|c| (c.0 - 50.0).abs() < 1e-9).unwrap();
    assert_eq!(p50.1, 500, "{p50:?}");
    let p90 = curve.iter().find(|c| (c.0 - 90.0).abs() < 1e-9).unwrap();
    assert!((900..=901).contains(&p90.1), "{p90:?}");
    // Ticks get denser towards 100%: there are points beyond 99.9%.
    assert!(curve.iter().any(|c| c.0 > 99.9 && c.0 < 100.0), "{curve:?}");
}

#[test]
fn percentile_curve_matches_the_summary_and_shows_a_tail() {
    let mut h = TimingHistograms::new(&NAMES);
    // 99.5% of cycles at 50 µs, 0.5% at 2 ms.
    for i in 0..100_000u64 {
        h.record(2, if i % 200 == 0 { 2_000_000 } else { 50_000 });
    }
    let curve = h.percentile_curve(2);
    let s = &h.summary()["roundtrip"];
    assert_eq!(curve.last().unwrap().1, s.max_ns);
    let tail_starts = curve.iter().position(|c| c.1 > s.p50_ns).unwrap();
    assert_close(s.p50_ns, 50_000);
    assert!(curve[..tail_starts].iter().all(|c| c.1 == s.p50_ns));
    assert!(curve[tail_starts - 1].0 < 99.5 && curve[tail_starts].0 >= 99.5);
    assert!(curve[tail_starts..].iter().all(|c| c.1 == s.max_ns));
}

#[test]
fn percentile_curve_is_empty_without_values() {
    let mut h = TimingHistograms::new(&NAMES);
    h.record(1, 7);
    assert!(h.percentile_curve(0).is_empty(), "empty histogram");
    assert!(h.percentile_curve(NAMES.len()).is_empty(), "bad index");
    assert!(h.percentile_curve(usize::MAX).is_empty(), "bad index");
    assert_eq!(h.percentile_curve(1), [(0.0, 7), (100.0, 7)]);
}

/// Everything a reader needs from one `.hlog` file.
struct ParsedLog {
    start_time: Vec<Duration>,
    base_time: Vec<Duration>,
    /// (start, duration, histogram) per interval line.
    intervals: Vec<(Duration, Duration, Histogram<u64>)>,
}

fn parse_log(bytes: &[u8]) -> ParsedLog {
    let mut parsed = ParsedLog {
        start_time: Vec::new(),
        base_time: Vec::new(),
        intervals: Vec::new(),
    };
    let mut deserializer = Deserializer::new();
    for entry in IntervalLogIterator::new(bytes) {
        match entry.expect("log parses") {
            LogEntry::StartTime(t) => parsed.start_time.push(t),
            LogEntry::BaseTime(t) => parsed.base_time.push(t),
            LogEntry::Interval(interval) => {
                assert_eq!(interval.tag(), None, "intervals are untagged");
                let encoded = interval.encoded_histogram();
                let bytes = base64_decode(encoded);
                let h: Histogram<u64> = deserializer
                    .deserialize(&mut bytes.as_slice())
                    .expect("histogram deserialises");
                assert_eq!(
                    interval.max(),
                    h.max() as f64,
                    "Interval_Max is the max in ns"
                );
                parsed
                    .intervals
                    .push((interval.start_timestamp(), interval.duration(), h));
            }
        }
    }
    parsed
}

/// Standard base64 (the interval log's histogram encoding), so the test needs no extra crate.
fn base64_decode(s: &str) -> Vec<u8> {
    fn sextet(c: u8) -> u32 {
        match c {
            b'A'..=b'Z' => u32::from(c - b'A'),
            b'a'..=b'z' => u32::from(c - b'a') + 26,
            b'0'..=b'9' => u32::from(c - b'0') + 52,
            b'+' => 62,
            b'/' => 63,
            _ => panic!("not base64: {c:#x}"),
        }
    }
    let s = s.trim_end_matches('=').as_bytes();
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for &c in s {
        acc = (acc << 6) | sextet(c);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    out
}

#[test]
fn three_intervals_read_back_per_file() {
    let dir = temp_dir("three-intervals");
    let names = ["wake_latency", "cycle_period"];
    let start_time_s = 1_700_000_000.25;
    let mut hists = TimingHistograms::new(&names);
    let mut logs = IntervalLogs::create(&dir, &names, start_time_s).unwrap();
    let mut spare = hists.spare_intervals();

    // Interval k has 1000·(k+1) wake latencies around 10 µs·(k+1) and, to show empty intervals
    // are written too, cycle periods only in interval 1.
    for k in 0..3u64 {
        for i in 0..1000 * (k + 1) {
            hists.record(0, 10_000 * (k + 1) + i % 7);
        }
        if k == 1 {
            for _ in 0..500 {
                hists.record(1, 1_000_000);
            }
        }
        // As the supervisor does it: swap on the loop thread, write elsewhere.
        hists.swap_intervals(&mut spare);
        logs.write_interval(&mut spare, k as f64, 1.0).unwrap();
    }
    logs.flush().unwrap();
    drop(logs);

    // The whole-run histograms kept everything.
    let summary = hists.summary();
    assert_eq!(summary["wake_latency"].count, 6000);
    assert_eq!(summary["cycle_period"].count, 500);

    let text = fs::read_to_string(dir.join("wake_latency.hlog")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with("#[Logged with nerve-supervisor "),
        "{text}"
    );
    assert_eq!(lines[1], "#[Histogram log format version 1.3]");
    assert_eq!(
        lines[2],
        "#[StartTime: 1700000000.250 (seconds since epoch)]"
    );
    assert_eq!(
        lines[3],
        "#[BaseTime: 1700000000.250 (seconds since epoch)]"
    );
    assert_eq!(
        lines[4],
        r#""StartTimestamp","Interval_Length","Interval_Max","Interval_Compressed_Histogram""#
    );
    assert!(lines[5].starts_with("0.000,1.000,"), "{}", lines[5]);
    assert_eq!(lines.len(), 8, "5 header lines and 3 intervals:\n{text}");

    let start = Duration::from_millis(1_700_000_000_250);
    for name in names {
        let parsed = parse_log(&fs::read(dir.join(format!("{name}.hlog"))).unwrap());
        assert_eq!(parsed.start_time, [start], "{name}");
        assert_eq!(parsed.base_time, [start], "{name}");
        assert_eq!(parsed.intervals.len(), 3, "{name}");
        for (k, (t0, len, _)) in parsed.intervals.iter().enumerate() {
            assert_eq!(*t0, Duration::from_secs(k as u64), "{name}");
            assert_eq!(*len, Duration::from_secs(1), "{name}");
        }
    }

    let wake = parse_log(&fs::read(dir.join("wake_latency.hlog")).unwrap());
    for (k, (_, _, h)) in wake.intervals.iter().enumerate() {
        let k = k as u64;
        assert_eq!(
            h.len(),
            1000 * (k + 1),
            "interval {k} holds only its own values"
        );
        assert_close(h.value_at_quantile(0.0), 10_000 * (k + 1));
        assert_close(h.max(), 10_000 * (k + 1) + 6);
        // The reader sees the histogram's configured range, 1 ns ..= 10 s.
        assert_eq!(h.high(), 10_000_000_000);
    }
    let cycle = parse_log(&fs::read(dir.join("cycle_period.hlog")).unwrap());
    let counts: Vec<u64> = cycle.intervals.iter().map(|(_, _, h)| h.len()).collect();
    assert_eq!(counts, [0, 500, 0]);

    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn create_names_the_file_it_cannot_create() {
    let dir = temp_dir("missing-dir").join("does-not-exist");
    let err = match IntervalLogs::create(&dir, &NAMES, 1_700_000_000.0) {
        Ok(_) => panic!("created logs in a missing directory"),
        Err(e) => e,
    };
    let expected = dir.join("wake_latency.hlog");
    assert!(
        err.to_string().contains(&*expected.to_string_lossy()),
        "{err}"
    );
    assert_eq!(err.kind(), std::io::ErrorKind::NotFound);
    fs::remove_dir_all(dir.parent().unwrap()).unwrap();
}

#[test]
fn bad_times_and_mismatched_histograms_are_rejected() {
    let dir = temp_dir("rejects");
    assert!(IntervalLogs::create(&dir, &NAMES, f64::NAN).is_err());
    assert!(IntervalLogs::create(&dir, &NAMES, -1.0).is_err());

    let mut logs = IntervalLogs::create(&dir, &NAMES, 1_700_000_000.0).unwrap();
    let mut other = TimingHistograms::new(&["wake_latency"]).spare_intervals();
    let err = logs.write_interval(&mut other, 0.0, 1.0).unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);

    let mut set = TimingHistograms::new(&NAMES).spare_intervals();
    let err = logs.write_interval(&mut set, -1.0, 1.0).unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
    logs.write_interval(&mut set, 0.0, 1.0).unwrap();
    logs.flush().unwrap();
    fs::remove_dir_all(&dir).unwrap();
}
