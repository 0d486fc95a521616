//! Where the sans-IO state machines put the frames they emit.

use nerve_can::{CanBus, Frame, SendError};

/// Takes the frames a master or a drive emits, in order.
pub trait FrameSink {
    fn send(&mut self, frame: Frame);
}

/// Collects frames (allocates: for tests and tools, not a real-time path).
impl FrameSink for Vec<Frame> {
    fn send(&mut self, frame: Frame) {
        self.push(frame);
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
    fn send(&mut self, frame: Frame) {
        if let Err(e) = self.bus.send(&frame) {
            self.failed += 1;
            self.first_error.get_or_insert(e);
        }
    }
}
