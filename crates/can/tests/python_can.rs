//! Interop with python-can 4.6.1: a real python-can process on the udp_multicast bus, frames
//! both ways, and a recorded can.log read back with `can.CanutilsLogReader`.
//!
//! These tests fail when python-can is missing (tools/setup.sh installs it), unless
//! NERVE_ALLOW_SKIP=1.

use std::net::IpAddr;
use std::path::PathBuf;
use std::time::Duration;

use nerve_can::testing::{PythonPeer, receive_within, require_python_modules, unique_port};
use nerve_can::{
    CanBus, CanId, DEFAULT_GROUP_V4, DEFAULT_GROUP_V6, ErrorFrame, Frame, InProcessBus, Recorder,
    RecordingBus, UdpMulticastBus, UdpMulticastConfig, controller_status, error_class,
};

const PYTHON_CAN: [(&str, &str); 1] = [("can", "4.6.1")];
const LONG: Duration = Duration::from_secs(20);

fn script(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(name)
}

/// A frame as the python scripts print it: "ID EXT REMOTE ERROR DLC DATA".
fn describe(frame: &Frame) -> String {
    let (id, ext) = match frame {
        Frame::Error(e) => (e.class(), false),
        _ => frame.id().map(|id| (id.raw(), id.is_extended())).unwrap(),
    };
    let data: String = frame.payload().iter().map(|b| format!("{b:02X}")).collect();
    let data = if data.is_empty() { "-".into() } else { data };
    let remote = matches!(frame, Frame::Remote(_));
    let error = matches!(frame, Frame::Error(_));
    format!(
        "{id:X} {} {} {} {} {data}",
        ext as u8,
        remote as u8,
        error as u8,
        frame.dlc()
    )
}

fn extended(id: u32, data: &[u8]) -> Frame {
    Frame::data(CanId::extended(id).unwrap(), data).unwrap()
}

/// One of each kind: standard and extended data frames of several lengths, remote frames,
/// an error frame (bus-off with the controller's TX passive bit).
fn every_kind() -> Vec<Frame> {
    let std = |id| CanId::standard(id).unwrap();
    let mut detail = [0; 8];
    detail[1] = controller_status::TX_PASSIVE;
    vec![
        Frame::data(std(0x000), &[0x01, 0x00]).unwrap(),
        Frame::data(std(0x080), &[]).unwrap(),
        Frame::data(std(0x181), &[0x2A, 0x36, 0x6C, 0x2B, 0xBA]).unwrap(),
        Frame::data(std(0x7FF), &[0xFF; 8]).unwrap(),
        extended(0x1234_5678, &[1, 2, 3]),
        Frame::remote(std(0x701), 0).unwrap(),
        Frame::remote(CanId::extended(0x18FF_0001).unwrap(), 8).unwrap(),
        Frame::Error(
            ErrorFrame::new(error_class::BUS_OFF | error_class::CONTROLLER, detail).unwrap(),
        ),
    ]
}

fn peer_on(group: IpAddr) -> (UdpMulticastBus, PythonPeer) {
    let port = unique_port();
    let bus = UdpMulticastBus::open(&UdpMulticastConfig {
        group: Some(group),
        port,
        ..Default::default()
    })
    .unwrap();
    let mut peer = PythonPeer::spawn(&script("peer.py"), &[group.to_string(), port.to_string()]);
    assert_eq!(peer.line(LONG), "ready");
    (bus, peer)
}

fn bye(bus: &mut UdpMulticastBus, peer: PythonPeer) {
    bus.send(&extended(0x1FFF_FFFF, b"bye")).unwrap();
    peer.finish(LONG);
}

fn frames_both_ways(group: IpAddr) {
    let (mut bus, mut peer) = peer_on(group);
    for frame in every_kind() {
        bus.send(&frame).unwrap();
        // python-can decoded what nerve sent ...
        assert_eq!(peer.line(LONG), describe(&frame));
        // ... and nerve decodes what python-can sends back.
        let echo = receive_within(&mut bus, LONG).expect("python-can's echo");
        assert_eq!(echo.frame, frame);
    }
    assert_eq!(bus.counters().malformed, 0);
    bye(&mut bus, peer);
}

#[test]
fn python_can_and_nerve_exchange_every_frame_kind_on_the_ipv6_group() {
    if !require_python_modules(&PYTHON_CAN) {
        return;
    }
    frames_both_ways(DEFAULT_GROUP_V6.into());
}

#[test]
fn python_can_and_nerve_exchange_every_frame_kind_on_the_ipv4_group() {
    if !require_python_modules(&PYTHON_CAN) {
        return;
    }
    frames_both_ways(DEFAULT_GROUP_V4.into());
}

#[test]
fn can_fd_frames_from_python_can_are_counted_and_skipped() {
    if !require_python_modules(&PYTHON_CAN) {
        return;
    }
    let (mut bus, peer) = peer_on(DEFAULT_GROUP_V6.into());
    bus.send(&extended(0x1FFF_FFFE, b"fd")).unwrap();
    let next = receive_within(&mut bus, LONG).expect("the classic frame after the FD one");
    assert_eq!(
        next.frame,
        Frame::data(CanId::standard(0x321).unwrap(), b"after").unwrap()
    );
    assert_eq!(bus.counters().unsupported, 1);
    bye(&mut bus, peer);
}

/// How python-can's reader sees a frame of a candump log: "CHANNEL ID EXT REMOTE ERROR DLC
/// DATA". It knows only the error class bus-error (0x80) as an error frame, and keeps
/// nothing else of it (not even the channel); any other error-frame line it reads as an
/// extended data frame whose id is the error classes.
fn as_python_reads_the_log(frame: &Frame) -> String {
    match frame {
        Frame::Error(e) if e.class() & error_class::BUS_ERROR != 0 => "None 0 1 0 1 0 -".into(),
        Frame::Error(e) => format!("can0 {}", describe(&extended(e.class(), e.data()))),
        other => format!("can0 {}", describe(other)),
    }
}

#[test]
fn a_recorded_can_log_reads_back_with_python_cans_candump_reader() {
    if !require_python_modules(&PYTHON_CAN) {
        return;
    }
    let dir = std::env::temp_dir().join(format!("nerve-can-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("can.log");
    let (recorder, tap) = Recorder::start(&path, "can0", 1024).unwrap();
    let bus = InProcessBus::new(64);
    let mut master = RecordingBus::new(bus.endpoint(), tap);
    let mut drive = bus.endpoint();

    // Sent and received frames alike go to the log, in the order they passed.
    let mut frames = every_kind();
    frames.push(Frame::Error(
        ErrorFrame::new(
            error_class::BUS_ERROR | error_class::PROTOCOL,
            [0, 0, 0x08, 0, 0, 0, 0, 0],
        )
        .unwrap(),
    ));
    let wall_before = std::time::SystemTime::now();
    for (i, frame) in frames.iter().enumerate() {
        if i % 2 == 0 {
            master.send(frame).unwrap();
        } else {
            drive.send(frame).unwrap();
            assert_eq!(master.try_receive().unwrap().unwrap().frame, *frame);
        }
    }
    let (_, tap) = master.into_parts();
    drop(tap);
    let report = recorder.finish().unwrap();
    assert_eq!((report.written, report.dropped), (frames.len() as u64, 0));

    let mut reader = PythonPeer::spawn(&script("read_log.py"), &[path.display().to_string()]);
    let epoch_s = |t: std::time::SystemTime| {
        t.duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64()
    };
    let mut last = epoch_s(wall_before) - 1.0;
    for frame in &frames {
        let line = reader.line(LONG);
        let (timestamp, described) = line.split_once(' ').unwrap();
        let timestamp: f64 = timestamp.parse().unwrap();
        assert!(timestamp >= last, "timestamps go forward: {line}");
        last = timestamp;
        assert_eq!(described, as_python_reads_the_log(frame), "{line}");
    }
    assert!(last <= epoch_s(std::time::SystemTime::now()) + 1.0);
    reader.finish(LONG);
    std::fs::remove_dir_all(&dir).unwrap();
}
