//! The recorder's writer thread runs at normal scheduling even when a real-time thread
//! starts it (threads inherit SCHED_FIFO), and writes what was recorded.

use nerve_can::{CanBus, CanId, Frame, InProcessBus, Recorder, RecordingBus};

/// Scheduling policy (field 41 of /proc/.../stat) of every thread named `name`.
fn policies_of_threads_named(name: &str) -> Vec<u32> {
    let mut policies = Vec::new();
    for task in std::fs::read_dir("/proc/self/task").unwrap() {
        let dir = task.unwrap().path();
        let comm = std::fs::read_to_string(dir.join("comm")).unwrap_or_default();
        if comm.trim() != name {
            continue;
        }
        let stat = std::fs::read_to_string(dir.join("stat")).unwrap();
        // Fields after the command, which is in parentheses and may contain spaces.
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        let policy = after.split_whitespace().nth(38).unwrap().parse().unwrap();
        policies.push(policy);
    }
    policies
}

#[test]
fn the_writer_thread_leaves_real_time_scheduling_and_writes_every_frame() {
    let dir = std::env::temp_dir().join(format!("nerve-can-recorder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("can.log");
    let started = std::thread::spawn(move || {
        // A real-time caller, as the plant's loop thread is (where permitted).
        let param = libc::sched_param { sched_priority: 1 };
        // SAFETY: sched_setscheduler reads `param` only; pid 0 is this thread.
        let fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
        let recorder = Recorder::start(&path, "can0", 64).unwrap();
        (fifo, recorder, path)
    });
    let (fifo, (recorder, tap), path) = started.join().unwrap();
    println!("started from a SCHED_FIFO thread: {fifo}");
    assert_eq!(
        policies_of_threads_named("can-recorder"),
        [libc::SCHED_OTHER as u32]
    );

    let bus = InProcessBus::new(8);
    let mut a = RecordingBus::new(bus.endpoint(), tap);
    let mut b = bus.endpoint();
    let frame = Frame::data(CanId::standard(0x181).unwrap(), &[0x2A, 0x36]).unwrap();
    a.send(&frame).unwrap();
    b.send(&frame).unwrap();
    a.try_receive().unwrap().unwrap();
    drop(a);
    let report = recorder.finish().unwrap();
    assert_eq!((report.written, report.dropped), (2, 0));
    let log = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = log.lines().collect();
    assert_eq!(lines.len(), 2);
    assert!(
        lines.iter().all(|l| l.ends_with(") can0 181#2A36")),
        "{log}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
