//! Applies the RT set-up, prints the report, then runs a periodic loop on an
//! RT thread and prints its wake-up latency. A quick "is this machine set up
//! for real time?" check:
//!
//! ```text
//! cargo run --release -p nerve-rt --example rt_report -- [--priority 80] [--cpu 1]
//!     [--no-lock] [--no-dma] [--cycles 1000] [--period-us 1000]
//! ```

use std::process::ExitCode;

use nerve_rt::{DEFAULT_STACK_BYTES, PeriodicClock, RtRequest, apply, spawn_normal_thread};

struct Args {
    priority: u8,
    cpu: Option<usize>,
    lock_memory: bool,
    dma_latency: bool,
    cycles: u64,
    period_ns: u64,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        priority: 80,
        cpu: None,
        lock_memory: true,
        dma_latency: true,
        cycles: 1000,
        period_ns: 1_000_000,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || -> Result<u64, String> {
            let v = it.next().ok_or(format!("{flag} needs a value"))?;
            v.parse().map_err(|e| format!("{flag} {v}: {e}"))
        };
        match flag.as_str() {
            "--priority" => args.priority = value()?.try_into().map_err(|_| "priority > 255")?,
            "--cpu" => args.cpu = Some(value()? as usize),
            "--cycles" => args.cycles = value()?,
            "--period-us" => args.period_ns = value()?.max(1) * 1_000,
            "--no-lock" => args.lock_memory = false,
            "--no-dma" => args.dma_latency = false,
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(args)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(args) => args,
        Err(e) => {
            eprintln!("rt_report: {e}");
            return ExitCode::from(2);
        }
    };
    // Process-wide items first, before any thread exists.
    let (process, _guard) = apply(&RtRequest {
        lock_memory: args.lock_memory,
        dma_latency: args.dma_latency,
        ..Default::default()
    });
    let thread_req = RtRequest {
        priority: Some(args.priority),
        cpu: args.cpu,
        ..Default::default()
    };
    let worker = spawn_normal_thread("rt-report", DEFAULT_STACK_BYTES, move || {
        let (thread, _) = apply(&thread_req);
        (thread, measure(args.cycles, args.period_ns))
    });
    let (thread, stats) = worker.expect("spawn").join().expect("worker panicked");

    println!("process set-up:\n{process}\nthread set-up:\n{thread}");
    println!("{stats}");
    if process.all_applied() && thread.all_applied() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn measure(cycles: u64, period_ns: u64) -> String {
    if cycles == 0 {
        return "no cycles measured".to_owned();
    }
    let mut clock = PeriodicClock::starting_now(period_ns);
    let (mut min, mut max, mut sum, mut overruns) = (u64::MAX, 0, 0, 0);
    for _ in 0..cycles {
        let latency = clock.wait().latency_ns();
        (min, max, sum) = (min.min(latency), max.max(latency), sum + latency);
        overruns += u64::from(latency >= period_ns);
    }
    let mean = sum / cycles;
    format!(
        "{cycles} cycles of {} us: wake-up latency min {} us, mean {} us, max {} us, overruns {overruns}",
        period_ns / 1_000,
        min / 1_000,
        mean / 1_000,
        max / 1_000
    )
}
