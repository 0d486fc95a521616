//! The CiA 402 adapter on `SocketCanBus` against a SocketCAN fake where the kernel has no
//! AF_CAN: one end of an AF_UNIX SOCK_SEQPACKET pair carries `struct can_frame`s (one per
//! datagram, as a CAN_RAW socket does), the other is the "kernel" with the drive cell's
//! two simulated drives behind it. The adapter's own send and receive code runs, so what a
//! real interface does to it is seen end to end: error frames of each class, a bus-off, and
//! a transmit queue that stays full (nobody drains it: EAGAIN here, ENOBUFS on `can0`).

use std::os::fd::{AsRawFd, OwnedFd};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::time::Duration;

use nerve_can::{AnyBus, CanId, Frame, SocketCanBus, controller_status as cs, error_class as ec};
use nerve_cia402::{Cia402Adapter, FrameSink, JointMeasurement, SimDrive};
use nerve_config::CellConfig;
use nerve_plant::{FaultKind, PlantAdapter};

const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// What the fake kernel does next.
const RUN: u8 = 0;
/// Error frames that stop nothing (error passive, lost arbitration, restarted), once.
const WARN: u8 = 1;
/// A bus-off error frame, once.
const BUS_OFF: u8 = 2;
/// Stops draining the adapter's socket: its transmit queue fills.
const STALL: u8 = 3;
const END: u8 = 4;

fn raw(can_id: u32, dlc: u8, data: &[u8]) -> [u8; 16] {
    let mut r = [0u8; 16];
    r[..4].copy_from_slice(&can_id.to_ne_bytes());
    r[4] = dlc;
    r[8..8 + data.len()].copy_from_slice(data);
    r
}

fn write_raw(fd: &OwnedFd, r: &[u8; 16]) -> bool {
    // SAFETY: 16 initialised bytes to our own socket.
    unsafe { libc::write(fd.as_raw_fd(), r.as_ptr().cast(), 16) == 16 }
}

/// The drives' frames into the "kernel", as can_frames.
struct KernelSink<'a>(&'a OwnedFd);

impl FrameSink for KernelSink<'_> {
    fn send(&mut self, frame: Frame) -> bool {
        let r = match frame {
            Frame::Data(f) => raw(f.id().raw(), f.dlc(), f.data()),
            Frame::Remote(f) => raw(f.id().raw() | CAN_RTR_FLAG, f.dlc(), &[]),
            Frame::Error(_) => return false,
        };
        write_raw(self.0, &r)
    }
}

fn to_frame(r: &[u8; 16]) -> Option<Frame> {
    let id = u32::from_ne_bytes(r[..4].try_into().unwrap());
    if id & (CAN_EFF_FLAG | CAN_ERR_FLAG) != 0 {
        return None;
    }
    let can_id = CanId::standard((id & 0x7FF) as u16).ok()?;
    if id & CAN_RTR_FLAG != 0 {
        return Frame::remote(can_id, r[4]).ok();
    }
    Frame::data(can_id, &r[8..8 + usize::from(r[4].min(8))]).ok()
}

/// The fake kernel and the two drives behind it, until `mode` says END.
fn kernel(cell: CellConfig, peer: OwnedFd, mode: Arc<AtomicU8>) {
    let cfg = nerve_cia402::cell::section(&cell).unwrap();
    let now = nerve_can::monotonic_ns;
    let mut drives: Vec<SimDrive> = nerve_cia402::cell::sim_drives(&cell, cfg, now())
        .into_iter()
        .map(|c| SimDrive::new(c).unwrap())
        .collect();
    for d in &mut drives {
        d.power_on(now(), &mut KernelSink(&peer));
    }
    loop {
        match mode.load(Ordering::Acquire) {
            END => return,
            WARN => {
                let frames = [
                    (ec::CONTROLLER, cs::RX_PASSIVE),
                    (ec::LOST_ARBITRATION, 0),
                    (ec::RESTARTED, 0),
                ];
                for (class, status) in frames {
                    write_raw(&peer, &raw(CAN_ERR_FLAG | class, 8, &[0, status, 0, 0]));
                }
                mode.store(RUN, Ordering::Release);
            }
            BUS_OFF => {
                write_raw(&peer, &raw(CAN_ERR_FLAG | ec::BUS_OFF, 8, &[]));
                mode.store(RUN, Ordering::Release);
            }
            STALL => {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
            _ => {}
        }
        let mut pfd = libc::pollfd {
            fd: peer.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut pfd, 1, 1) };
        let mut r = [0u8; 16];
        // SAFETY: reading into our own 16-byte buffer.
        while unsafe { libc::read(peer.as_raw_fd(), r.as_mut_ptr().cast(), 16) } == 16 {
            let Some(frame) = to_frame(&r) else { continue };
            let t = now();
            for d in &mut drives {
                if nerve_cia402::codec::is_sync(&frame) {
                    d.set_measured(JointMeasurement::default());
                }
                d.on_frame(t, &frame, &mut KernelSink(&peer));
            }
        }
        for d in &mut drives {
            d.poll(now(), &mut KernelSink(&peer));
        }
    }
}

/// The drive cell on the fake, started: its adapter, the kernel's mode and thread.
fn started() -> (Cia402Adapter, Arc<AtomicU8>, std::thread::JoinHandle<()>) {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper-two-link-cia402.toml");
    let cell = CellConfig::load(&path).unwrap();
    let (a, b) =
        socket2::Socket::pair(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None).unwrap();
    // A short transmit queue, as a CAN interface's txqueuelen is.
    a.set_send_buffer_size(4096).unwrap();
    b.set_nonblocking(true).unwrap();
    let bus = SocketCanBus::from_fd(OwnedFd::from(a)).unwrap();
    let mode = Arc::new(AtomicU8::new(RUN));
    let kernel = {
        let (cell, mode) = (cell.clone(), mode.clone());
        std::thread::spawn(move || kernel(cell, OwnedFd::from(b), mode))
    };
    let mut adapter = Cia402Adapter::on_bus(&cell, AnyBus::SocketCan(bus), None).unwrap();
    adapter.start().unwrap();
    (adapter, mode, kernel)
}

/// One tick: measure (a fifth of the period), command zero torque, wait out the period.
fn tick(adapter: &mut Cia402Adapter) -> Result<(), nerve_plant::PlantFault> {
    let t0 = nerve_can::monotonic_ns();
    adapter.measure(t0 + 200_000)?;
    adapter.apply(&[0.0, 0.0])?;
    let rest = (t0 + 1_000_000).saturating_sub(nerve_can::monotonic_ns());
    std::thread::sleep(Duration::from_nanos(rest));
    Ok(())
}

/// Ticks until a fault, at most `ticks`.
fn until_fault(adapter: &mut Cia402Adapter, ticks: u32) -> Option<nerve_plant::PlantFault> {
    (0..ticks).find_map(|_| tick(adapter).err())
}

#[test]
fn error_frames_are_counted_and_a_bus_off_stops_the_arm() {
    let (mut adapter, mode, kernel) = started();
    for _ in 0..100 {
        tick(&mut adapter).unwrap();
    }
    // Error passive, lost arbitration, a restart: counted, nothing stopped.
    mode.store(WARN, Ordering::Release);
    for _ in 0..100 {
        tick(&mut adapter).unwrap();
    }
    let unused = adapter.diagnostics().unused_frames;
    for kind in ["error_passive", "lost_arbitration", "bus_restarted"] {
        assert!(
            unused.iter().any(|(k, n)| *k == kind && *n == 1),
            "{kind}: {unused:?}"
        );
    }
    // Bus off: the master's frames no longer reach the drives.
    mode.store(BUS_OFF, Ordering::Release);
    let fault = until_fault(&mut adapter, 100).expect("a bus-off stops the arm");
    assert_eq!(fault.kind, FaultKind::Bus, "{fault}");
    mode.store(END, Ordering::Release);
    kernel.join().unwrap();
}

#[test]
fn a_transmit_queue_that_stays_full_stops_the_arm_after_the_missed_cycle_budget() {
    let (mut adapter, mode, kernel) = started();
    for _ in 0..100 {
        tick(&mut adapter).unwrap();
    }
    // Nobody drains the socket: within a few ticks every send is refused, and after
    // plant.max_missed_cycles (3) ticks of torque commands that did not all go out, the
    // cycle fails: the drives would go on with the last torque they got.
    mode.store(STALL, Ordering::Release);
    let fault = until_fault(&mut adapter, 200).expect("a full queue stops the arm");
    assert_eq!(fault.kind, FaultKind::CommandsUnsent, "{fault}");
    assert!(adapter.health().transport_errors > 0);
    mode.store(END, Ordering::Release);
    kernel.join().unwrap();
}
