//! The udp_multicast bus between endpoints of this process (python-can peers: python_can.rs).

use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use nerve_can::testing::{receive_within, unique_port};
use nerve_can::{
    CanBus, CanId, DEFAULT_GROUP_V4, DEFAULT_GROUP_V6, Frame, OpenError, UdpMulticastBus,
    UdpMulticastConfig, datagram::DatagramError,
};

fn config(group: Option<IpAddr>, port: u16) -> UdpMulticastConfig {
    UdpMulticastConfig {
        group,
        port,
        ..Default::default()
    }
}

fn frame(id: u16, data: &[u8]) -> Frame {
    Frame::data(CanId::standard(id).unwrap(), data).unwrap()
}

const LONG: Duration = Duration::from_secs(10);

fn exchange_between_three_endpoints(group: Option<IpAddr>) {
    let port = unique_port();
    let mut a = UdpMulticastBus::open(&config(group, port)).unwrap();
    let mut b = UdpMulticastBus::open(&config(group, port)).unwrap();
    let mut c = UdpMulticastBus::open(&config(group, port)).unwrap();
    a.send(&frame(0x181, &[1, 2, 3])).unwrap();
    b.send(&frame(0x201, &[4])).unwrap();
    for (bus, expected) in [
        (&mut a, vec![frame(0x201, &[4])]),
        (&mut b, vec![frame(0x181, &[1, 2, 3])]),
        (&mut c, vec![frame(0x181, &[1, 2, 3]), frame(0x201, &[4])]),
    ] {
        let mut got: Vec<Frame> = expected
            .iter()
            .map(|_| receive_within(bus, LONG).expect("a frame").frame)
            .collect();
        got.sort_by_key(|f| f.id());
        assert_eq!(got, expected);
        // Its own frame came back through multicast loopback and was dropped.
        assert!(receive_within(bus, Duration::from_millis(50)).is_none());
    }
    assert_eq!(a.counters().sent, 1);
    assert_eq!(c.counters().received, 2);
}

#[test]
fn endpoints_on_the_default_ipv6_group_share_frames_and_drop_their_own() {
    let bus = UdpMulticastBus::open(&config(None, unique_port())).unwrap();
    assert_eq!(bus.group().ip(), IpAddr::from(DEFAULT_GROUP_V6));
    exchange_between_three_endpoints(None);
}

#[test]
fn the_ipv4_group_works_too() {
    exchange_between_three_endpoints(Some(DEFAULT_GROUP_V4.into()));
}

#[test]
fn a_custom_group_keeps_its_frames_apart_from_the_default_group() {
    let port = unique_port();
    let other: IpAddr = "ff15::6e65:7276:65".parse().unwrap();
    let mut default_a = UdpMulticastBus::open(&config(None, port)).unwrap();
    let mut default_b = UdpMulticastBus::open(&config(None, port)).unwrap();
    let mut custom = UdpMulticastBus::open(&config(Some(other), port)).unwrap();
    default_a.send(&frame(0x100, &[1])).unwrap();
    assert!(receive_within(&mut default_b, LONG).is_some());
    assert!(receive_within(&mut custom, Duration::from_millis(50)).is_none());
}

#[test]
fn receive_timestamps_are_monotonic_nanoseconds() {
    let port = unique_port();
    let mut a = UdpMulticastBus::open(&config(None, port)).unwrap();
    let mut b = UdpMulticastBus::open(&config(None, port)).unwrap();
    let before = nerve_can::monotonic_ns();
    a.send(&frame(0x1, &[])).unwrap();
    let r = receive_within(&mut b, LONG).unwrap();
    assert!(r.timestamp_ns >= before && r.timestamp_ns <= nerve_can::monotonic_ns());
}

#[test]
fn a_sub_millisecond_wait_times_out_without_traffic() {
    let mut bus = UdpMulticastBus::open(&config(None, unique_port())).unwrap();
    let start = Instant::now();
    assert!(!bus.wait_readable(Duration::from_micros(300)).unwrap());
    assert!(start.elapsed() >= Duration::from_micros(300));
}

#[test]
fn stray_datagrams_are_counted_with_the_reason_and_skipped() {
    let port = unique_port();
    let mut bus = UdpMulticastBus::open(&config(None, port)).unwrap();
    let mut peer = UdpMulticastBus::open(&config(None, port)).unwrap();
    let stranger = UdpSocket::bind("[::]:0").unwrap();
    let group = SocketAddr::new(DEFAULT_GROUP_V6.into(), port);
    stranger.send_to(b"hello", group).unwrap();
    peer.send(&frame(0x42, &[9])).unwrap();
    assert_eq!(
        receive_within(&mut bus, LONG).unwrap().frame,
        frame(0x42, &[9])
    );
    let counters = bus.counters();
    assert_eq!(counters.malformed, 1);
    assert_eq!(counters.last_malformed, Some(DatagramError::NotAMap));
}

#[test]
fn without_loopback_no_endpoint_on_this_host_hears_the_frames() {
    let port = unique_port();
    let quiet = UdpMulticastConfig {
        loopback: false,
        ..config(None, port)
    };
    let mut sender = UdpMulticastBus::open(&quiet).unwrap();
    let mut listener = UdpMulticastBus::open(&config(None, port)).unwrap();
    sender.send(&frame(0x7, &[])).unwrap();
    assert!(receive_within(&mut listener, Duration::from_millis(100)).is_none());
}

#[test]
fn a_unicast_group_is_refused() {
    let err = UdpMulticastBus::open(&config(Some("::1".parse().unwrap()), 1))
        .err()
        .unwrap();
    assert!(matches!(err, OpenError::NotMulticast { .. }));
    assert_eq!(
        err.to_string(),
        "udp_multicast bus: [::1]:1 is not a multicast address"
    );
}

#[test]
fn without_any_multicast_network_both_groups_are_named_in_the_error() {
    // An impossible hop limit fails on IPv6 and on IPv4 alike: the default group falls
    // back to IPv4, and the error reports both attempts.
    let err = UdpMulticastBus::open(&UdpMulticastConfig {
        hop_limit: 1000,
        ..config(None, unique_port())
    })
    .err()
    .unwrap();
    assert!(
        matches!(err, OpenError::NoMulticastNetwork { .. }),
        "{err:?}"
    );
    let message = err.to_string();
    assert!(
        message.contains("[ff15:7079:7468:6f6e:6465:6d6f:6d63:6173]"),
        "{message}"
    );
    assert!(message.contains("239.74.163.2"), "{message}");
    assert!(
        message.contains("cannot set the hop limit and loopback"),
        "{message}"
    );
}
