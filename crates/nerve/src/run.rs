//! `nerve run CELL.toml`: the three processes of a cell, started, watched and ended in order.
//!
//! Children are this same binary (`nerve supervisor|controller|plant`) with the same
//! overrides and one run directory. Ctrl-C and SIGTERM are forwarded to the plant, the clock
//! master, which ends the run with a final sample the others follow; whatever is still running
//! after a grace period is terminated, then killed. Exit 0 for a normal end, 2 for a safe
//! stop, 1 for errors.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use nerve_report::create_run_dir;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::common::{CellArgs, stop_flag, stopped};

/// A child process that is killed if this one lets go of it.
struct Guarded {
    name: &'static str,
    child: Child,
    status: Option<std::process::ExitStatus>,
}

impl Guarded {
    fn poll(&mut self) -> bool {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status.is_some()
    }

    fn signal(&self, sig: Signal) {
        if self.status.is_none() {
            let _ = kill(Pid::from_raw(self.child.id() as i32), sig);
        }
    }

    /// Waits up to `patience` for the child to exit.
    fn wait_for(&mut self, patience: Duration) -> bool {
        let until = Instant::now() + patience;
        while !self.poll() {
            if Instant::now() > until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        true
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        if !self.poll() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

pub fn run(args: &CellArgs, out: Option<&Path>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let dir = create_run_dir(out, Path::new(&cell.output.dir), &cell.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    let ns = cell.namespace();
    let stop = stop_flag()?;
    let exe =
        std::env::current_exe().map_err(|e| format!("cannot find the nerve executable: {e}"))?;
    let spawn = |name: &'static str, with_out: bool| -> Result<Guarded, String> {
        let mut cmd = Command::new(&exe);
        cmd.arg(name)
            .arg(&args.cell)
            .arg("--namespace")
            .arg(&ns)
            .arg("--duration")
            .arg(cell.timing.duration_s.to_string());
        cmd.arg("--mode").arg(match cell.timing.mode {
            nerve_config::LoopMode::Realtime => "realtime",
            nerve_config::LoopMode::Lockstep => "lockstep",
        });
        if with_out {
            cmd.arg("--out").arg(&dir);
        }
        cmd.stdin(Stdio::null());
        // A group of its own: Ctrl-C in the terminal reaches nerve run only, which ends the
        // run through the plant; the others must not stop before the plant's last sample.
        cmd.process_group(0);
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start nerve {name}: {e}"))?;
        Ok(Guarded {
            name,
            child,
            status: None,
        })
    };
    eprintln!(
        "nerve run: {} ({:?}, {} s at {} Hz), namespace {ns}, run directory {}",
        cell.name,
        cell.timing.mode,
        cell.timing.duration_s,
        cell.timing.rate_hz,
        dir.display()
    );
    let mut supervisor = spawn("supervisor", true)?;
    let mut controller = spawn("controller", true)?;
    let mut plant = spawn("plant", true)?;

    // Watch: the plant ends the run; a signal is forwarded to it.
    let mut forwarded = false;
    while !plant.poll() {
        if stopped(&stop) && !forwarded {
            eprintln!("nerve run: stopping (signal forwarded to the plant)");
            plant.signal(Signal::SIGTERM);
            forwarded = true;
        }
        // Peers that die are the plant's business: it safe-stops (or times out at start).
        std::thread::sleep(Duration::from_millis(20));
    }
    // The others follow the plant's last sample; give them time, then insist. A plant that
    // failed sent no last sample: end the others at once.
    let plant_failed = !matches!(plant.status.and_then(|s| s.code()), Some(0) | Some(2));
    let patience = if plant_failed {
        Duration::from_millis(200)
    } else {
        Duration::from_secs(10)
    };
    for child in [&mut supervisor, &mut controller] {
        if !child.wait_for(patience) {
            eprintln!("nerve run: {} did not end; terminating it", child.name);
            child.signal(Signal::SIGTERM);
            if !child.wait_for(Duration::from_secs(2)) {
                let _ = child.child.kill();
                child.poll();
            }
        }
    }

    let summary_path = dir.join("summary.json");
    let summary: Option<serde_json::Value> = std::fs::read_to_string(&summary_path)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    let plant_status: Option<serde_json::Value> =
        std::fs::read_to_string(dir.join("plant-status.json"))
            .ok()
            .and_then(|s| serde_json::from_str(&s).ok());
    match &summary {
        Some(s) => print_run_summary(s, &dir),
        None => eprintln!(
            "nerve run: the supervisor wrote no summary (it exited with {:?})",
            supervisor.status
        ),
    }
    let safe_stop = summary.as_ref().is_some_and(|s| !s["safe_stop"].is_null())
        || plant_status
            .as_ref()
            .is_some_and(|p| !p["safe_stop"].is_null());
    if let Some(p) = plant_status.as_ref().filter(|p| !p["safe_stop"].is_null())
        && summary.as_ref().is_none_or(|s| s["safe_stop"].is_null())
    {
        println!(
            "  SAFE STOP       {} at seq {} (reported by the plant): {}",
            p["safe_stop"]["reason"], p["safe_stop"]["seq"], p["safe_stop"]["detail"]
        );
    }
    let failed = summary.is_none()
        || summary
            .as_ref()
            .is_some_and(|s| !s["error"].is_null() && s["safe_stop"].is_null())
        || plant
            .status
            .is_none_or(|s| !matches!(s.code(), Some(0) | Some(2)));
    Ok(if safe_stop {
        ExitCode::from(2)
    } else if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn print_run_summary(s: &serde_json::Value, dir: &Path) {
    let unit = if s["tracking"]["space"] == "task" {
        "m"
    } else {
        "rad"
    };
    println!(
        "{} ({}, {}): {} cycles at {} Hz",
        s["cell"].as_str().unwrap_or("?"),
        s["controller"].as_str().unwrap_or("?"),
        s["mode"].as_str().unwrap_or("?"),
        s["cycles"],
        s["rate_hz"]
    );
    let t = &s["tracking"];
    println!(
        "  tracking error  rms {:.3e} {unit}   second half {}   max {:.3e} {unit}",
        t["rms"].as_f64().unwrap_or(f64::NAN),
        nerve_report::metrics::format_metric(t["rms_second_half"].as_f64(), unit),
        t["max"].as_f64().unwrap_or(f64::NAN)
    );
    if let Some(timing) = s["timing"].as_object() {
        for (name, h) in timing {
            let us = |k: &str| h[k].as_f64().unwrap_or(0.0) / 1e3;
            println!(
                "  {name:<18} p50 {:8.1} us  p99 {:8.1} us  p99.9 {:8.1} us  max {:9.1} us  ({} samples)",
                us("p50_ns"),
                us("p99_ns"),
                us("p999_ns"),
                us("max_ns"),
                h["count"]
            );
        }
    }
    println!("  deadline misses {}", s["deadline_misses"]);
    println!(
        "  samples         published {} received {} lost {}",
        s["samples"]["published"], s["samples"]["received"], s["samples"]["lost"]
    );
    if !s["safe_stop"].is_null() {
        let st = &s["safe_stop"];
        println!(
            "  SAFE STOP       {} at seq {} (t = {} s): {}",
            st["reason"].as_str().unwrap_or("?"),
            st["seq"],
            st["t_s"],
            st["detail"].as_str().unwrap_or("")
        );
    }
    if let Some(e) = s["error"].as_str() {
        println!("  error           {e}");
    }
    println!("  run directory   {}", dir.display());
}
