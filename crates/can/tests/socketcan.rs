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
