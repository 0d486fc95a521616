//! Interop with the reference CANopen stack: python `canopen` 2.4.1 as the master of a
//! nerve simulated drive on the udp_multicast bus (NMT, boot-up, SDO reads and writes,
//! CiA 301 aborts, heartbeat). Fails when canopen is missing (tools/setup.sh installs it),
//! unless NERVE_ALLOW_SKIP=1.

mod common;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use common::drive_config;
use nerve_can::testing::{PythonPeer, require_python_modules, unique_port};
use nerve_can::{CanBus, DEFAULT_GROUP_V6, UdpMulticastBus, UdpMulticastConfig, monotonic_ns};
use nerve_cia402::{BusSink, SimDrive};

const LONG: Duration = Duration::from_secs(20);

#[test]
fn python_canopen_masters_a_nerve_simulated_drive() {
    if !require_python_modules(&[("can", "4.6.1"), ("canopen", "2.4.1")]) {
        return;
    }
    let port = unique_port();
    let mut bus = UdpMulticastBus::open(&UdpMulticastConfig {
        port,
        ..Default::default()
    })
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let host = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut drive = SimDrive::new(drive_config(5)).unwrap();
            drive.power_on(monotonic_ns(), &mut BusSink::new(&mut bus));
            while !stop.load(Ordering::Relaxed) {
                bus.wait_readable(Duration::from_millis(1)).unwrap();
                while let Some(r) = bus.try_receive().unwrap() {
                    drive.on_frame(r.timestamp_ns, &r.frame, &mut BusSink::new(&mut bus));
                }
                drive.poll(monotonic_ns(), &mut BusSink::new(&mut bus));
            }
        })
    };
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/canopen_master.py");
    let mut python = PythonPeer::spawn(
        &script,
        &[DEFAULT_GROUP_V6.to_string(), port.to_string(), "5".into()],
    );
    let expected = [
        "ready",
        "booted",
        "device_type 00020192",
        "rated_torque 2500",
        "device_name nerve drive-sim",
        "mode_display 10",
        "abort 2000:00 06020000",
        "abort 1000:01 06090011",
        "abort 6041:00 06010002",
        "abort 6060:00 06090030",
        "heartbeat PRE-OPERATIONAL",
    ];
    for line in expected {
        assert_eq!(python.line(LONG), line);
    }
    python.finish(LONG);
    stop.store(true, Ordering::Relaxed);
    host.join().unwrap();
}
