//! Where the sans-IO state machines put the frames they emit.

use nerve_can::{CanBus, Frame, SendError};

/// Takes the frames a master or a drive emits, in order.
pub trait FrameSink {
    /// Hands `frame` on; false when it could not be (a transmit queue that is full, a bus
    /// that is down): the frame is lost, and the sender may count it.
    fn send(&mut self, frame: Frame) -> bool;
}

/// Collects frames (allocates: for tests and tools, not a real-time path).
impl FrameSink for Vec<Frame> {
    fn send(&mut self, frame: Frame) -> bool {
        self.push(frame);
        true
    }
}

/// Sends each frame on a bus at once. A failed send is counted and the first error kept;
/// the frame is not retried (a full TX queue only gets fuller).
pub struct BusSink<'a, B: CanBus> {
    bus: &'a mut B,
    failed: u32,
    first_error: Option<SendError>,
}

impl<'a, B: CanBus> BusSink<'a, B> {
    pub fn new(bus: &'a mut B) -> Self {
        Self {
            bus,
            failed: 0,
            first_error: None,
        }
    }

    /// Frames that could not be sent.
    pub fn failed(&self) -> u32 {
        self.failed
    }

    /// The first send error, if any.
    pub fn first_error(&self) -> Option<SendError> {
        self.first_error
    }
}

impl<B: CanBus> FrameSink for BusSink<'_, B> {
    fn send(&mut self, frame: Frame) -> bool {
        match self.bus.send(&frame) {
            Ok(()) => true,
            Err(e) => {
                self.failed += 1;
                self.first_error.get_or_insert(e);
                false
            }
        }
    }
}

/// Frames held back by a fixed delay, as a drive that answers late puts them on the bus: a
/// sink that queues each frame with its due time, and [`DelayLine::flush`] sends the due
/// ones. Fixed capacity, allocation-free; a frame beyond it is sent at once (counted).
pub struct DelayLine {
    delay_ns: u64,
    now_ns: u64,
    /// A drive's synchronous window (0x1007): with a delay beyond it, its TPDOs are
    /// discarded, as a drive that honours the window does with answers it cannot send in it.
    window_ns: Option<u64>,
    /// TPDOs discarded for coming after the window.
    pub discarded: u64,
    queue: [Option<(u64, Frame)>; 32],
    /// Frames that found the line full and went out without their delay.
    pub overflowed: u64,
    /// Frames the line delayed.
    pub delayed: u64,
    overflow: Option<Frame>,
}

impl DelayLine {
    pub fn new(delay_ns: u64) -> Self {
        Self {
            delay_ns,
            now_ns: 0,
            window_ns: None,
            discarded: 0,
            queue: [None; 32],
            overflowed: 0,
            delayed: 0,
            overflow: None,
        }
    }

    /// The time the frames sent from now on were emitted at (their delay counts from it).
    pub fn at(&mut self, now_ns: u64) -> &mut Self {
        self.now_ns = now_ns;
        self
    }

    /// The synchronous window of the drive whose frames go through the line (see
    /// [`SimDrive::sync_window_ns`](crate::SimDrive::sync_window_ns)).
    pub fn window(&mut self, window_ns: Option<u64>) -> &mut Self {
        self.window_ns = window_ns;
        self
    }

    /// Sends the frames due by `now_ns`, in order of their due times.
    pub fn flush(&mut self, now_ns: u64, out: &mut impl FrameSink) {
        if let Some(f) = self.overflow.take() {
            out.send(f);
        }
        loop {
            let next = self
                .queue
                .iter()
                .enumerate()
                .filter_map(|(i, e)| e.map(|(due, _)| (due, i)))
                .filter(|(due, _)| *due <= now_ns)
                .min();
            let Some((_, i)) = next else {
                break;
            };
            if let Some((_, f)) = self.queue[i].take() {
                out.send(f);
            }
        }
    }

    /// When the next held frame is due, if one is held.
    pub fn next_due_ns(&self) -> Option<u64> {
        self.queue
            .iter()
            .filter_map(|e| e.map(|(due, _)| due))
            .min()
    }
}

impl FrameSink for DelayLine {
    fn send(&mut self, frame: Frame) -> bool {
        let tpdo = matches!(&frame, Frame::Data(f) if !f.id().is_extended()
            && crate::codec::cob::TPDO.contains(&((f.id().raw() & 0x780) as u16)));
        if tpdo && self.window_ns.is_some_and(|w| self.delay_ns > w) {
            self.discarded += 1;
            return true;
        }
        let due = self.now_ns.saturating_add(self.delay_ns);
        match self.queue.iter_mut().find(|e| e.is_none()) {
            Some(slot) => {
                *slot = Some((due, frame));
                self.delayed += 1;
            }
            None => {
                self.overflowed += 1;
                self.overflow = Some(frame);
            }
        }
        true
    }
}
