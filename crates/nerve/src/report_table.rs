//! The short summary table printed at the end of a run.

use std::path::Path;
use std::time::Duration;

use nerve_report::Summary;

pub fn print_summary(s: &Summary, dir: &Path, wall: Option<Duration>) {
    let unit = if s.tracking.space == "task" {
        "m"
    } else {
        "rad"
    };
    let t = &s.tracking;
    println!(
        "{} ({}, {} space, {}): {} ticks at {} Hz = {} s{}",
        s.cell,
        s.controller,
        t.space,
        s.mode,
        s.cycles,
        s.rate_hz,
        s.cycles as f64 / s.rate_hz,
        wall.map(|w| format!(", {:.1} ms wall", w.as_secs_f64() * 1e3))
            .unwrap_or_default()
    );
    println!(
        "  tracking error  rms {:.3e} {unit}   second half {}   max {:.3e} {unit}",
        t.rms,
        nerve_report::metrics::format_metric(t.rms_second_half, unit),
        t.max
    );
    match t.settle_s {
        Some(at) => println!(
            "  settled         at {at:.3} s (error < {:e} {unit} from then on)",
            t.settle_tolerance
        ),
        None => println!(
            "  settled         never (error < {:e} {unit})",
            t.settle_tolerance
        ),
    }
    for (j, (max, min)) in s.torque.max_nm.iter().zip(&s.torque.min_nm).enumerate() {
        println!(
            "  torque joint {}  max {max:8.2} N m   min {min:8.2} N m",
            j + 1
        );
    }
    println!(
        "  chatter         {:.4} N m per tick (mean |tau_k - tau_k-1|)",
        s.torque.chatter_nm
    );
    if let Some(end) = &s.end {
        match end.at_rest_s {
            Some(at) => println!(
                "  end             at rest {:.3} s after the end began at {:.3} s",
                at - end.began_s,
                end.began_s
            ),
            None => println!(
                "  end             NOT AT REST within plant.end_timeout_s of {:.3} s (a real-time plant would end in an end_timeout safe stop)",
                end.began_s
            ),
        }
    }
    if let Some(stop) = &s.safe_stop {
        println!(
            "  SAFE STOP       {} at seq {} (t = {:.3} s): {}",
            stop.reason, stop.seq, stop.t_s, stop.detail
        );
    }
    println!("  run directory   {}", dir.display());
}
