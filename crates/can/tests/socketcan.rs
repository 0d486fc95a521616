//! SocketCAN on a kernel without AF_CAN (this machine): opening says so and names the
//! interface. Where AF_CAN exists, a missing interface is reported as such.

use nerve_can::{AnyBus, BusSpec, OpenError, SocketCanBus};

fn kernel_has_af_can() -> bool {
    socket2::Socket::new_raw(
        socket2::Domain::from(libc::AF_CAN),
        socket2::Type::RAW,
        Some(socket2::Protocol::from(libc::CAN_RAW)),
    )
    .is_ok()
}

#[test]
fn opening_names_the_interface_and_the_missing_kernel_support() {
    let err = SocketCanBus::open("can0")
        .err()
        .expect("open must fail here");
    let message = err.to_string();
    if kernel_has_af_can() {
        assert!(matches!(err, OpenError::NoSuchInterface { .. }) || message.contains("can0"));
        return;
    }
    assert!(
        matches!(&err, OpenError::AfCanUnavailable { interface } if interface == "can0"),
        "{err:?}"
    );
    assert!(message.contains("can0"), "{message}");
    assert!(message.contains("AF_CAN is unavailable"), "{message}");
}

#[test]
fn any_bus_reports_the_same_error() {
    let spec = BusSpec::SocketCan {
        interface: "nervecan7".into(),
    };
    let message = AnyBus::open(&spec)
        .err()
        .expect("open must fail")
        .to_string();
    assert!(message.contains("nervecan7"), "{message}");
}

/// A SocketCAN fake where the kernel has no AF_CAN: one end of an AF_UNIX SOCK_SEQPACKET
/// pair carries `struct can_frame`s, one per datagram, as a CAN_RAW socket does, so
/// `SocketCanBus`'s own send and receive code runs against it.
mod fake {
    use std::os::fd::{AsRawFd, OwnedFd};

    pub const CAN_ERR_FLAG: u32 = 0x2000_0000;

    pub fn pair() -> (nerve_can::SocketCanBus, OwnedFd) {
        let (a, b) = socket2::Socket::pair(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None)
            .expect("socketpair");
        b.set_nonblocking(true).unwrap();
        (
            nerve_can::SocketCanBus::from_fd(OwnedFd::from(a)).unwrap(),
            OwnedFd::from(b),
        )
    }

    /// Writes one raw frame from the far end (the kernel's side).
    pub fn inject(peer: &OwnedFd, can_id: u32, data: [u8; 8]) {
        let mut raw = [0u8; 16];
        raw[..4].copy_from_slice(&can_id.to_ne_bytes());
        raw[4] = 8;
        raw[8..].copy_from_slice(&data);
        // SAFETY: writing 16 initialised bytes to our own socket.
        let n = unsafe { libc::write(peer.as_raw_fd(), raw.as_ptr().cast(), raw.len()) };
        assert_eq!(n, 16);
    }

    /// Reads one raw frame at the far end: (can_id, dlc, data), or None when none waits.
    pub fn take(peer: &OwnedFd) -> Option<(u32, u8, [u8; 8])> {
        let mut raw = [0u8; 16];
        // SAFETY: reading into our own 16-byte buffer.
        let n = unsafe { libc::read(peer.as_raw_fd(), raw.as_mut_ptr().cast(), raw.len()) };
        (n == 16).then(|| {
            let mut data = [0u8; 8];
            data.copy_from_slice(&raw[8..]);
            (
                u32::from_ne_bytes(raw[..4].try_into().unwrap()),
                raw[4],
                data,
            )
        })
    }
}

#[test]
fn a_socketcan_fake_carries_frames_error_frames_and_a_full_transmit_queue() {
    use nerve_can::{CanBus, CanId, Frame, SendError, controller_status as cs, error_class as ec};
    let (mut bus, peer) = fake::pair();
    // Frames both ways, as the kernel hands them over.
    let sync = Frame::data(CanId::standard(0x080).unwrap(), &[]).unwrap();
    bus.send(&sync).unwrap();
    assert_eq!(fake::take(&peer), Some((0x080, 0, [0; 8])));
    fake::inject(&peer, 0x181, [0x27, 0x16, 1, 2, 3, 4, 5, 6]);
    let r = bus.try_receive().unwrap().expect("a frame");
    assert_eq!(
        r.frame,
        Frame::data(
            CanId::standard(0x181).unwrap(),
            &[0x27, 0x16, 1, 2, 3, 4, 5, 6]
        )
        .unwrap()
    );
    // Error frames of each class the master tells apart (linux/can/error.h).
    let cases = [
        (ec::BUS_OFF, 0u8),
        (ec::CONTROLLER, cs::RX_PASSIVE | cs::TX_PASSIVE),
        (ec::LOST_ARBITRATION, 0),
        (ec::RESTARTED, 0),
    ];
    for (class, status) in cases {
        fake::inject(
            &peer,
            fake::CAN_ERR_FLAG | class,
            [0, status, 0, 0, 0, 0, 0, 0],
        );
    }
    let mut seen = Vec::new();
    while let Some(r) = bus.try_receive().unwrap() {
        let Frame::Error(e) = r.frame else {
            panic!("{:?}", r.frame)
        };
        seen.push((e.class(), e.is_bus_off(), e.is_error_passive()));
    }
    assert_eq!(
        seen,
        [
            (ec::BUS_OFF, true, false),
            (ec::CONTROLLER, false, true),
            (ec::LOST_ARBITRATION, false, false),
            (ec::RESTARTED, false, false),
        ]
    );
    assert_eq!(bus.counters().error_frames, 4);
    // Nobody drains the far end: the transmit queue fills (EAGAIN here, ENOBUFS on a CAN
    // interface), each refused frame counted, never blocking, never retried.
    let frame = Frame::data(CanId::standard(0x201).unwrap(), &[0; 4]).unwrap();
    let mut sent = 0;
    let refused = loop {
        match bus.send(&frame) {
            Ok(()) => sent += 1,
            Err(e) => break e,
        }
        assert!(sent < 1_000_000, "the queue never filled");
    };
    assert_eq!(refused, SendError::TxQueueFull);
    assert!(sent > 0);
    assert_eq!(bus.counters().tx_queue_full, 1);
    // Drained, it carries frames again.
    while fake::take(&peer).is_some() {}
    bus.send(&frame).unwrap();
}
