//! The master and simulated drives in two threads over the real udp_multicast bus, on
//! CLOCK_MONOTONIC: the set-up the CiA 402 plant and `nerve drive-sim` run as two processes.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use common::*;
use nerve_can::testing::unique_port;
use nerve_can::{CanBus, UdpMulticastBus, UdpMulticastConfig, monotonic_ns};
use nerve_cia402::{
    BusSink, CycleFault, DriveState, JointMeasurement, Master, SimDrive, StartProgress,
};

fn open(port: u16) -> UdpMulticastBus {
    UdpMulticastBus::open(&UdpMulticastConfig {
        port,
        ..Default::default()
    })
    .unwrap()
}

/// Hosts the drives on one endpoint until `stop`, moving each joint one period per SYNC.
fn host_drives(mut bus: UdpMulticastBus, ids: Vec<u8>, stop: Arc<AtomicBool>) -> Vec<SimDrive> {
    let mut drives: Vec<(SimDrive, Joint)> = ids
        .iter()
        .map(|&id| (SimDrive::new(drive_config(id)).unwrap(), Joint::default()))
        .collect();
    for (d, _) in &mut drives {
        d.power_on(monotonic_ns(), &mut BusSink::new(&mut bus));
    }
    let dt = PERIOD.as_secs_f64();
    while !stop.load(Ordering::Relaxed) {
        bus.wait_readable(Duration::from_micros(500)).unwrap();
        while let Some(r) = bus.try_receive().unwrap() {
            let sync = nerve_cia402::codec::is_sync(&r.frame);
            for (d, joint) in &mut drives {
                if sync {
                    joint.step(d.actuation(), dt);
                    d.set_measured(JointMeasurement {
                        position_rad: joint.position,
                        velocity_rad_s: joint.velocity,
                        torque_nm: joint.applied,
                    });
                }
                d.on_frame(r.timestamp_ns, &r.frame, &mut BusSink::new(&mut bus));
            }
        }
        for (d, _) in &mut drives {
            d.poll(monotonic_ns(), &mut BusSink::new(&mut bus));
        }
    }
    drives.into_iter().map(|(d, _)| d).collect()
}

fn drain(master: &mut Master, bus: &mut UdpMulticastBus) {
    while let Some(r) = bus.try_receive().unwrap() {
        master.on_frame(r.timestamp_ns, &r.frame);
    }
}

/// One cycle as a plant runs it, then sleeps out the period. The deadline is generous:
/// this VM stalls a vCPU for tens of ms now and then.
fn cycle(
    master: &mut Master,
    bus: &mut UdpMulticastBus,
    torques: &[f64],
) -> Result<Option<u64>, CycleFault> {
    let sync_at = monotonic_ns();
    master.begin_cycle(sync_at, &mut BusSink::new(bus)).unwrap();
    while !master.cycle_complete() && monotonic_ns() - sync_at < 500_000_000 {
        bus.wait_readable(Duration::from_micros(200)).unwrap();
        drain(master, bus);
    }
    let latency = master.end_cycle().map(|s| s.tpdo_latency_ns);
    master.command(torques, &mut BusSink::new(bus)).unwrap();
    let next = sync_at + PERIOD.as_nanos() as u64;
    std::thread::sleep(Duration::from_nanos(next.saturating_sub(monotonic_ns())));
    latency
}

#[test]
fn master_and_drives_in_two_threads_start_and_cycle_over_udp_multicast() {
    let port = unique_port();
    let mut bus = open(port);
    let stop = Arc::new(AtomicBool::new(false));
    let host = {
        let (drive_bus, stop) = (open(port), Arc::clone(&stop));
        std::thread::spawn(move || host_drives(drive_bus, vec![1, 2], stop))
    };
    let mut params = master_params(&[1, 2]);
    // Under load this VM leaves a thread unscheduled for 100 ms now and then; the drives'
    // host would then read the master's heartbeats late and take it for dead. The
    // in-process tests check the consumer time on simulated time.
    params.drive_consumer_timeout = Duration::from_secs(2);
    let mut master = Master::new(params).unwrap();
    loop {
        let now = monotonic_ns();
        match master.poll_start(now, &mut BusSink::new(&mut bus)).unwrap() {
            StartProgress::Done => break,
            StartProgress::Pending { next_poll_ns } => {
                let wait = next_poll_ns.saturating_sub(now).min(1_000_000);
                bus.wait_readable(Duration::from_nanos(wait)).unwrap();
                drain(&mut master, &mut bus);
            }
        }
    }

    let mut latencies = Vec::new();
    for k in 0..300 {
        let torque = if k < 200 { 2.0 } else { 0.0 };
        let latency = cycle(&mut master, &mut bus, &[torque, -torque])
            .unwrap_or_else(|f| panic!("cycle {k}: {f}"));
        latencies.push(latency.unwrap());
    }
    let moved = master.state().position.clone();
    assert!(
        moved[0] > 0.0 && moved[1] < 0.0,
        "the joints followed the torques: {moved:?}"
    );

    master.quick_stop(&mut BusSink::new(&mut bus));
    for _ in 0..2000 {
        let _ = cycle(&mut master, &mut bus, &[0.0, 0.0]);
        if master.at_rest() {
            break;
        }
    }
    assert!(master.at_rest());
    stop.store(true, Ordering::Relaxed);
    let drives = host.join().unwrap();
    for d in &drives {
        assert_eq!(d.status().state, DriveState::QuickStopActive);
    }
    latencies.sort_unstable();
    eprintln!(
        "SYNC to last TPDO over udp_multicast, 2 drives in another thread: p50 {} us, p99 {} us",
        latencies[latencies.len() / 2] / 1000,
        latencies[latencies.len() * 99 / 100] / 1000
    );
}
