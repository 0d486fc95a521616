//! After opening, sending, receiving and waiting allocate nothing, on every backend this
//! kernel can open (SocketCAN cannot be opened here: no AF_CAN), through every path: a frame
//! sent, a frame received, nothing waiting, the endpoint's own datagram dropped, a stray
//! datagram counted, a full receive queue, a wait that times out and one that wakes, and
//! the recorder's queue, full or not.

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use nerve_alloc_count::{CountingAllocator, allocations_in};
use nerve_can::testing::unique_port;
use nerve_can::{
    CanBus, CanId, DEFAULT_GROUP_V6, ErrorFrame, Frame, InProcessBus, Recorder, RecordingBus,
    UdpMulticastBus, UdpMulticastConfig, error_class,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn frames() -> [Frame; 3] {
    [
        Frame::data(CanId::standard(0x181).unwrap(), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        Frame::remote(CanId::extended(0x1234).unwrap(), 2).unwrap(),
        Frame::Error(ErrorFrame::new(error_class::BUS_OFF, [0; 8]).unwrap()),
    ]
}

/// Waits (without allocating) until `bus` has a frame and returns it.
fn receive_one(bus: &mut impl CanBus) -> Frame {
    loop {
        if let Some(r) = bus.try_receive().unwrap() {
            return r.frame;
        }
        bus.wait_readable(Duration::from_secs(1)).unwrap();
    }
}

#[test]
fn udp_multicast_send_receive_and_wait_are_allocation_free() {
    let port = unique_port();
    let config = UdpMulticastConfig {
        port,
        ..Default::default()
    };
    let mut a = UdpMulticastBus::open(&config).unwrap();
    let mut b = UdpMulticastBus::open(&config).unwrap();
    let stranger = UdpSocket::bind("[::]:0").unwrap();
    let group = SocketAddr::new(DEFAULT_GROUP_V6.into(), port);

    let ((), count) = allocations_in(|| {
        for frame in frames() {
            a.send(&frame).unwrap();
            assert_eq!(receive_one(&mut b), frame);
        }
        // `a` reads its own three datagrams back and drops them, then finds nothing.
        while a.wait_readable(Duration::from_millis(20)).unwrap() {
            assert!(a.try_receive().unwrap().is_none());
        }
        assert!(!a.wait_readable(Duration::from_micros(100)).unwrap());
    });
    assert_eq!(count, 0, "allocations in udp_multicast send/receive/wait");

    stranger.send_to(b"\x91\x00", group).unwrap();
    b.wait_readable(Duration::from_secs(1)).unwrap();
    let (received, count) = allocations_in(|| b.try_receive().unwrap());
    assert!(received.is_none());
    assert_eq!(b.counters().malformed, 1);
    assert_eq!(count, 0, "allocations while skipping a stray datagram");
}

#[test]
fn in_process_send_receive_and_wait_are_allocation_free() {
    let bus = InProcessBus::new(2);
    let mut a = bus.endpoint();
    let mut b = bus.endpoint();
    let ((), count) = allocations_in(|| {
        for frame in frames() {
            a.send(&frame).unwrap();
            assert!(b.wait_readable(Duration::from_secs(1)).unwrap());
            assert_eq!(b.try_receive().unwrap().unwrap().frame, frame);
        }
        assert!(b.try_receive().unwrap().is_none());
        assert!(!b.wait_readable(Duration::from_micros(100)).unwrap());
        // Three frames into a queue of two: one dropped and counted.
        for frame in frames() {
            a.send(&frame).unwrap();
        }
        assert_eq!(b.counters().rx_dropped, 1);
    });
    assert_eq!(count, 0, "allocations in in-process send/receive/wait");
}

#[test]
fn a_recording_bus_records_without_allocating_even_when_its_queue_is_full() {
    let dir = std::env::temp_dir().join(format!("nerve-can-noalloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (recorder, tap) = Recorder::start(dir.join("can.log"), "can0", 4).unwrap();
    let bus = InProcessBus::new(64);
    let mut a = RecordingBus::new(bus.endpoint(), tap);
    let mut b = bus.endpoint();
    let ((), count) = allocations_in(|| {
        // 2100 frames sent in a burst: a writer waking every 5 ms drains a queue of 4 at most
        // a few times meanwhile, so most are dropped.
        for _ in 0..700 {
            for frame in frames() {
                a.send(&frame).unwrap();
            }
        }
        for frame in frames() {
            b.send(&frame).unwrap();
        }
        while a.try_receive().unwrap().is_some() {}
    });
    assert_eq!(count, 0, "allocations while recording");
    let dropped = a.recorder_dropped();
    drop(a);
    let report = recorder.finish().unwrap();
    assert_eq!(report.written + report.dropped, 2103);
    assert_eq!(report.dropped, dropped);
    assert!(dropped > 0, "a queue of 4 cannot take a burst of 2100");
    std::fs::remove_dir_all(&dir).unwrap();
}
