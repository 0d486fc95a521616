//! Round trip of one frame over the udp_multicast bus: to a python-can 4.6.1 process that
//! echoes it (the reference peer), beside the baseline of a nerve endpoint echoing it from
//! another thread, measured in the same run.
//!
//!     cargo bench -p nerve-can --bench udp_roundtrip

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nerve_can::testing::{PythonPeer, receive_within, require_python_modules, unique_port};
use nerve_can::{CanBus, CanId, DEFAULT_GROUP_V6, Frame, UdpMulticastBus, UdpMulticastConfig};

const ROUND_TRIPS: usize = 5000;
/// One round trip per 250 us: 8000 datagrams/s. This VM's eth0, which carries the
/// multicast group as it does for python-can, drains about 15 000 a second; faster, sends
/// fail with TxQueueFull.
const PACE: Duration = Duration::from_micros(250);

fn open(port: u16) -> UdpMulticastBus {
    UdpMulticastBus::open(&UdpMulticastConfig {
        port,
        ..Default::default()
    })
    .unwrap()
}

/// Sends a frame, waits for its echo; returns the sorted round trips in ns.
fn measure(bus: &mut UdpMulticastBus) -> Vec<u64> {
    let mut trips = Vec::with_capacity(ROUND_TRIPS);
    for i in 0..ROUND_TRIPS + 100 {
        let frame =
            Frame::data(CanId::standard(0x181).unwrap(), &(i as u32).to_le_bytes()).unwrap();
        let start = Instant::now();
        bus.send(&frame).unwrap();
        let echo = receive_within(bus, Duration::from_secs(5)).expect("an echo");
        let elapsed = start.elapsed().as_nanos() as u64;
        assert_eq!(echo.frame, frame);
        // The first 100 warm up caches and the peer's interpreter.
        if i >= 100 {
            trips.push(elapsed);
        }
        std::thread::sleep(PACE.saturating_sub(start.elapsed()));
    }
    trips.sort_unstable();
    trips
}

fn report(what: &str, trips: &[u64]) {
    let at = |q: f64| trips[((trips.len() as f64 * q) as usize).min(trips.len() - 1)] as f64 / 1e3;
    println!(
        "{what:<48} p50 {:7.1} us  p90 {:7.1} us  p99 {:7.1} us  ({} round trips)",
        at(0.5),
        at(0.9),
        at(0.99),
        trips.len()
    );
}

fn main() {
    let port = unique_port();
    let mut bus = open(port);
    let stop = Arc::new(AtomicBool::new(false));
    let echo = {
        let (mut peer, stop) = (open(port), Arc::clone(&stop));
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                if let Some(r) = receive_within(&mut peer, Duration::from_millis(10)) {
                    peer.send(&r.frame).unwrap();
                }
            }
        })
    };
    report("baseline: nerve echo in another thread", &measure(&mut bus));
    stop.store(true, Ordering::Relaxed);
    echo.join().unwrap();

    if !require_python_modules(&[("can", "4.6.1")]) {
        return;
    }
    let port = unique_port();
    let mut bus = open(port);
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/peer.py");
    let mut python = PythonPeer::spawn(&script, &[DEFAULT_GROUP_V6.to_string(), port.to_string()]);
    assert_eq!(python.line(Duration::from_secs(20)), "ready");
    // peer.py prints every frame it echoes; read them on a thread so its pipe never fills.
    let printed = std::thread::spawn(move || {
        for _ in 0..ROUND_TRIPS + 100 {
            python.line(Duration::from_secs(20));
        }
        python
    });
    report(
        "python-can 4.6.1 echo (another process)",
        &measure(&mut bus),
    );
    let python = printed.join().unwrap();
    bus.send(&Frame::data(CanId::extended(0x1FFF_FFFF).unwrap(), b"bye").unwrap())
        .unwrap();
    python.finish(Duration::from_secs(20));
}
