//! Commands a running cell as a program of its own would: moves every joint 0.1 rad and
//! waits for it to be done, servos back along a half cosine at 250 Hz (the first joint in a
//! joint-space cell, the tip 2 cm along x in a task-space one: a servo target's velocity and
//! acceleration are in the cell's own space), then holds and gives control back.
//!
//! ```text
//! cargo run -p nerve-client --example move_and_servo -- NAMESPACE
//! cargo run -p nerve-client --example move_and_servo -- --socket /run/nerve/CELL.sock
//! ```
//!
//! NAMESPACE is the cell's (`nerve run --namespace`, or its name); with `--socket` the
//! program joins as a member of the cell's `commands.group` over its Unix socket.

use std::f64::consts::PI;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use nerve_client::{Client, Error, MoveOptions, Target};

/// The servo stream's rate and length.
const RATE_HZ: f64 = 250.0;
const SERVO_S: f64 = 1.0;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let connected = match args.as_slice() {
        [flag, path] if flag == "--socket" => {
            Client::connect_socket(Path::new(path), "move_and_servo")
        }
        [namespace] => Client::connect(namespace, "move_and_servo"),
        _ => {
            eprintln!("usage: move_and_servo NAMESPACE | --socket PATH");
            return ExitCode::from(2);
        }
    };
    match connected.and_then(|mut cell| run(&mut cell)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("move_and_servo: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cell: &mut Client) -> Result<(), Error> {
    cell.claim(Duration::from_secs(1))?;
    let start = cell.state(Duration::from_secs(1))?.q().to_vec();

    // A move: every joint 0.1 rad on, jerk-limited, at half the cell's speed.
    let target: Vec<f64> = start.iter().map(|q| q + 0.1).collect();
    let began = Instant::now();
    let done = cell
        .move_to(
            Target::Joints(&target),
            MoveOptions {
                velocity_scaling: 0.5,
                acceleration_scaling: 0.5,
            },
        )?
        .wait(Duration::from_secs(10))?;
    println!(
        "move_and_servo: moved to {:?} in {:.2} s (error {:.1e})",
        rounded(done.q()),
        began.elapsed().as_secs_f64(),
        done.error()
    );

    // A servo stream in the cell's own space: back along a half cosine, each target with
    // the path's velocity and acceleration there, one a period.
    let (task, from) = (done.task_space(), done.position().to_vec());
    let amplitude = if task { 0.01 } else { 0.05 };
    let period = Duration::from_secs_f64(1.0 / RATE_HZ);
    let t0 = Instant::now();
    let mut sent = 0u32;
    while t0.elapsed().as_secs_f64() < SERVO_S {
        let u = (t0.elapsed().as_secs_f64() / SERVO_S).min(1.0);
        let w = PI / SERVO_S;
        let mut p = from.clone();
        let mut v = vec![0.0; p.len()];
        let mut a = vec![0.0; p.len()];
        p[0] -= amplitude * (1.0 - (PI * u).cos());
        v[0] = -amplitude * w * (PI * u).sin();
        a[0] = -amplitude * w * w * (PI * u).cos();
        let target = if task {
            Target::Task(&p)
        } else {
            Target::Joints(&p)
        };
        cell.servo(target, Some(&v), Some(&a))?;
        sent += 1;
        if let Some(rest) = (t0 + period * sent).checked_duration_since(Instant::now()) {
            std::thread::sleep(rest);
        }
    }
    let refusals = cell.refusals()?;
    if let Some((id, why)) = refusals.first() {
        println!("move_and_servo: the cell refused target {id}: {why}");
    }

    // Hold where the stream left the arm, then give control back (the cell goes on holding).
    let held = cell.hold()?.wait(Duration::from_secs(5))?;
    println!(
        "move_and_servo: servoed {sent} targets at {RATE_HZ} Hz in {} space ({} refused, {} \
         stale) from {:?}; holding at {:?}",
        if task { "task" } else { "joint" },
        refusals.len(),
        held.0.stale,
        rounded(&from),
        rounded(held.position())
    );
    cell.release()
}

fn rounded(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| (x * 1e4).round() / 1e4).collect()
}
