//! A bus recording in candump log format (can-utils `candump -L`), which `canplayer` replays
//! and python-can's `can.CanutilsLogReader` reads:
//!
//! ```text
//! (1436509052.249713) can0 181#2A366C2BBA
//! (1436509052.250001) can0 12345678#R
//! (1436509052.250120) can0 20000040#0000000000000000
//! ```
//!
//! Standard ids have 3 hex digits, extended ids 8; a remote frame is `R` followed by its dlc
//! when not 0; an error frame is its id with CAN_ERR_FLAG (0x20000000) and the error
//! classes, and its 8 data bytes, as candump writes it.
//!
//! The real-time thread only copies each frame and its CLOCK_MONOTONIC timestamp into a
//! preallocated lock-free queue ([`RecorderTap::record`]); a full queue drops the entry and
//! counts it. A writer thread at normal scheduling formats and writes the lines, converting
//! timestamps to wall-clock time with the offset between the clocks taken at start.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use nix::time::{ClockId, clock_gettime};

use crate::bus::{BusCounters, CanBus, ReceiveError, Received, SendError, WaitError, monotonic_ns};
use crate::frame::Frame;

/// How often the writer thread looks for new entries when the queue was empty.
const WRITER_POLL: Duration = Duration::from_millis(5);

/// The writer's stack: it formats one line at a time into a buffered file.
const WRITER_STACK_BYTES: usize = 256 * 1024;

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("candump channel name {0:?} must be non-empty and without whitespace")]
    BadChannel(String),
    #[error("cannot create the bus recording {path}: {source}")]
    Create { path: PathBuf, source: io::Error },
    #[error("cannot start the bus recorder thread: {0}")]
    Spawn(io::Error),
    #[error("writing the bus recording {path} failed: {source}")]
    Write { path: PathBuf, source: io::Error },
    #[error("the bus recorder thread panicked")]
    Panicked,
}

/// What a finished recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderReport {
    pub written: u64,
    /// Entries lost because the queue was full.
    pub dropped: u64,
}

#[derive(Clone, Copy)]
struct Entry {
    frame: Frame,
    monotonic_ns: u64,
}

/// The real-time side of a recorder: hands frames to the writer thread without blocking.
pub struct RecorderTap {
    queue: rtrb::Producer<Entry>,
    dropped: Arc<AtomicU64>,
}

impl RecorderTap {
    /// Queues one frame for the log; never blocks or allocates, counts a drop when full.
    pub fn record(&mut self, frame: &Frame, monotonic_ns: u64) {
        let entry = Entry {
            frame: *frame,
            monotonic_ns,
        };
        if self.queue.push(entry).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Entries dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// The writer thread of a bus recording; [`Recorder::finish`] ends it.
pub struct Recorder {
    path: PathBuf,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    writer: Option<JoinHandle<io::Result<u64>>>,
}

impl Recorder {
    /// Creates `path` and starts the writer; `capacity` entries fit in the queue (at 1 kHz
    /// with two drives about 7 frames a cycle: 8192 holds a second of writer stall).
    /// `channel` is the interface name written on every line (`can0`).
    pub fn start(
        path: impl AsRef<Path>,
        channel: &str,
        capacity: usize,
    ) -> Result<(Recorder, RecorderTap), RecorderError> {
        let path = path.as_ref().to_path_buf();
        if channel.is_empty() || channel.contains(char::is_whitespace) {
            return Err(RecorderError::BadChannel(channel.to_owned()));
        }
        let file = File::create(&path).map_err(|source| RecorderError::Create {
            path: path.clone(),
            source,
        })?;
        let (producer, consumer) = rtrb::RingBuffer::new(capacity.max(1));
        let stop = Arc::new(AtomicBool::new(false));
        let dropped = Arc::new(AtomicU64::new(0));
        let writer = Writer {
            out: BufWriter::with_capacity(64 * 1024, file),
            channel: channel.to_owned(),
            realtime_offset_ns: realtime_ns() as i128 - monotonic_ns() as i128,
        };
        let thread_stop = Arc::clone(&stop);
        // start returns once the writer has left any real-time policy it inherited.
        let (ready, running) = std::sync::mpsc::sync_channel(0);
        // Normal scheduling from its first instruction (a thread inherits its creator's
        // policy, and the plant's loop thread may be SCHED_FIFO; nerve-rt sets it through
        // thread-priority), a small stack (under mlockall(MCL_FUTURE) a thread's whole stack
        // is locked), and any CPU rather than the loop's pinned one.
        let handle = nerve_rt::spawn_normal_thread("can-recorder", WRITER_STACK_BYTES, move || {
            let _ = nerve_rt::leave_cpus(&[]);
            // Ahead of ordinary processes: a writer that falls behind drops frames. Without
            // the right to it (no CAP_SYS_NICE) it runs at nice 0, and drops are counted.
            let _ = nerve_rt::set_own_nice(nerve_rt::RECORDER_NICE);
            let _ = ready.send(());
            writer.run(consumer, &thread_stop)
        })
        .map_err(RecorderError::Spawn)?;
        let _ = running.recv();
        Ok((
            Recorder {
                path,
                stop,
                dropped: Arc::clone(&dropped),
                writer: Some(handle),
            },
            RecorderTap {
                queue: producer,
                dropped,
            },
        ))
    }

    /// Writes what is queued, closes the file and reports the counts.
    pub fn finish(mut self) -> Result<RecorderReport, RecorderError> {
        self.stop.store(true, Ordering::Release);
        let handle = self.writer.take().ok_or(RecorderError::Panicked)?;
        let written = handle
            .join()
            .map_err(|_| RecorderError::Panicked)?
            .map_err(|source| RecorderError::Write {
                path: self.path.clone(),
                source,
            })?;
        Ok(RecorderReport {
            written,
            dropped: self.dropped.load(Ordering::Relaxed),
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(handle) = self.writer.take() {
            let _ = handle.join();
        }
    }
}

fn realtime_ns() -> u64 {
    clock_gettime(ClockId::CLOCK_REALTIME)
        .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
        .unwrap_or(0)
}

struct Writer {
    out: BufWriter<File>,
    channel: String,
    realtime_offset_ns: i128,
}

impl Writer {
    fn run(mut self, mut queue: rtrb::Consumer<Entry>, stop: &AtomicBool) -> io::Result<u64> {
        let mut written = 0;
        loop {
            // Read the flag before draining, so everything queued before it was set is written.
            let stopping = stop.load(Ordering::Acquire) || queue.is_abandoned();
            while let Ok(entry) = queue.pop() {
                let realtime = (entry.monotonic_ns as i128 + self.realtime_offset_ns).max(0);
                write_candump_line(&mut self.out, realtime as u64, &self.channel, &entry.frame)?;
                written += 1;
            }
            // Flushing whenever the queue runs dry keeps the file current if the process dies.
            self.out.flush()?;
            if stopping {
                return Ok(written);
            }
            std::thread::sleep(WRITER_POLL);
        }
    }
}

/// Writes one candump log line for `frame` seen at `realtime_ns` (ns since the epoch).
pub fn write_candump_line(
    out: &mut impl Write,
    realtime_ns: u64,
    channel: &str,
    frame: &Frame,
) -> io::Result<()> {
    let seconds = realtime_ns / 1_000_000_000;
    let micros = realtime_ns % 1_000_000_000 / 1000;
    write!(out, "({seconds:010}.{micros:06}) {channel} ")?;
    match frame {
        Frame::Data(f) => {
            write!(out, "{}#", f.id())?;
            for b in f.data() {
                write!(out, "{b:02X}")?;
            }
        }
        Frame::Remote(f) => {
            write!(out, "{}#R", f.id())?;
            if f.dlc() > 0 {
                write!(out, "{}", f.dlc())?;
            }
        }
        Frame::Error(f) => {
            write!(out, "{:08X}#", 0x2000_0000 | f.class())?;
            for b in f.data() {
                write!(out, "{b:02X}")?;
            }
        }
    }
    writeln!(out)
}

/// A bus whose every sent and received frame goes to a recording.
pub struct RecordingBus<B> {
    bus: B,
    tap: RecorderTap,
}

impl<B: CanBus> RecordingBus<B> {
    pub fn new(bus: B, tap: RecorderTap) -> Self {
        Self { bus, tap }
    }

    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// Entries the recording lost because its queue was full.
    pub fn recorder_dropped(&self) -> u64 {
        self.tap.dropped()
    }

    pub fn into_parts(self) -> (B, RecorderTap) {
        (self.bus, self.tap)
    }
}

impl<B: CanBus> CanBus for RecordingBus<B> {
    fn send(&mut self, frame: &Frame) -> Result<(), SendError> {
        self.bus.send(frame)?;
        self.tap.record(frame, monotonic_ns());
        Ok(())
    }

    fn try_receive(&mut self) -> Result<Option<Received>, ReceiveError> {
        let received = self.bus.try_receive()?;
        if let Some(r) = &received {
            self.tap.record(&r.frame, r.timestamp_ns);
        }
        Ok(received)
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, WaitError> {
        self.bus.wait_readable(timeout)
    }

    fn counters(&self) -> BusCounters {
        self.bus.counters()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{CanId, ErrorFrame, error_class};

    fn line(frame: Frame) -> String {
        let mut out = Vec::new();
        write_candump_line(&mut out, 1_436_509_052_249_713_123, "can0", &frame).unwrap();
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn lines_are_written_as_candump_writes_them() {
        let id = CanId::standard(0x181).unwrap();
        assert_eq!(
            line(Frame::data(id, &[0x2A, 0x36, 0x6C, 0x2B, 0xBA]).unwrap()),
            "(1436509052.249713) can0 181#2A366C2BBA\n"
        );
        assert_eq!(
            line(Frame::data(CanId::extended(0x181).unwrap(), &[]).unwrap()),
            "(1436509052.249713) can0 00000181#\n"
        );
        assert_eq!(
            line(Frame::remote(id, 0).unwrap()),
            "(1436509052.249713) can0 181#R\n"
        );
        assert_eq!(
            line(Frame::remote(CanId::extended(0x1234_5678).unwrap(), 3).unwrap()),
            "(1436509052.249713) can0 12345678#R3\n"
        );
        let mut data = [0; 8];
        data[1] = 0x04;
        let error = ErrorFrame::new(error_class::CONTROLLER, data).unwrap();
        assert_eq!(
            line(Frame::Error(error)),
            "(1436509052.249713) can0 20000004#0004000000000000\n"
        );
    }

    #[test]
    fn early_timestamps_keep_ten_second_digits() {
        let mut out = Vec::new();
        let frame = Frame::data(CanId::standard(1).unwrap(), &[1]).unwrap();
        write_candump_line(&mut out, 1_500_000, "vcan0", &frame).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "(0000000000.001500) vcan0 001#01\n"
        );
    }

    #[test]
    fn channels_with_whitespace_are_refused() {
        let dir = std::env::temp_dir().join(format!("nerve-can-rec-{}", std::process::id()));
        let err = Recorder::start(dir.join("x.log"), "can 0", 4)
            .err()
            .unwrap();
        assert!(err.to_string().contains("\"can 0\""), "{err}");
    }
}
