//! A bus inside one process, for tests: every endpoint receives the frames the others send,
//! as on a real bus, in send order, stamped when they were sent.
//!
//! Each endpoint's receive queue is allocated when the endpoint is created; a full queue
//! drops the frame for that endpoint alone and counts it ([`BusCounters::rx_dropped`]), as a
//! CAN controller's receive overflow would. Endpoints share one mutex and condition variable:
//! simple and allocation-free, but a lock, so this bus is for tests and benchmarks, not a
//! real-time path.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use crate::bus::{BusCounters, CanBus, ReceiveError, Received, SendError, WaitError, monotonic_ns};
use crate::frame::Frame;

/// The bus; hand out endpoints with [`InProcessBus::endpoint`].
#[derive(Clone)]
pub struct InProcessBus {
    shared: Arc<Shared>,
}

struct Shared {
    hub: Mutex<Hub>,
    frame_arrived: Condvar,
    queue_capacity: usize,
}

struct Hub {
    /// One slot per endpoint ever created; `None` once it was dropped.
    queues: Vec<Option<Queue>>,
}

struct Queue {
    frames: VecDeque<Received>,
    dropped: u64,
}

impl InProcessBus {
    /// A bus whose endpoints each hold up to `queue_capacity` unread frames.
    pub fn new(queue_capacity: usize) -> Self {
        Self {
            shared: Arc::new(Shared {
                hub: Mutex::new(Hub { queues: Vec::new() }),
                frame_arrived: Condvar::new(),
                queue_capacity: queue_capacity.max(1),
            }),
        }
    }

    /// A new endpoint; it receives every frame sent after this call by any other endpoint.
    pub fn endpoint(&self) -> InProcessEndpoint {
        let mut hub = self.shared.lock();
        hub.queues.push(Some(Queue {
            frames: VecDeque::with_capacity(self.shared.queue_capacity),
            dropped: 0,
        }));
        InProcessEndpoint {
            shared: Arc::clone(&self.shared),
            slot: hub.queues.len() - 1,
            counters: BusCounters::default(),
        }
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Hub> {
        // A panicking test thread must not take the bus down for the others.
        self.hub.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// One node's connection to an [`InProcessBus`].
pub struct InProcessEndpoint {
    shared: Arc<Shared>,
    slot: usize,
    counters: BusCounters,
}

impl InProcessEndpoint {
    fn queue<'h>(&self, hub: &'h mut Hub) -> &'h mut Queue {
        hub.queues[self.slot]
            .as_mut()
            .expect("an endpoint's queue lives as long as the endpoint")
    }
}

impl CanBus for InProcessEndpoint {
    fn send(&mut self, frame: &Frame) -> Result<(), SendError> {
        let received = Received {
            frame: *frame,
            timestamp_ns: monotonic_ns(),
        };
        {
            let mut hub = self.shared.lock();
            for (slot, queue) in hub.queues.iter_mut().enumerate() {
                let Some(queue) = queue else { continue };
                if slot == self.slot {
                    continue;
                }
                if queue.frames.len() < self.shared.queue_capacity {
                    queue.frames.push_back(received);
                } else {
                    queue.dropped += 1;
                }
            }
        }
        self.shared.frame_arrived.notify_all();
        self.counters.sent += 1;
        Ok(())
    }

    fn try_receive(&mut self) -> Result<Option<Received>, ReceiveError> {
        let mut hub = self.shared.lock();
        let received = self.queue(&mut hub).frames.pop_front();
        drop(hub);
        if let Some(r) = &received {
            self.counters.count_received(&r.frame);
        }
        Ok(received)
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, WaitError> {
        let hub = self.shared.lock();
        let slot = self.slot;
        let empty = |hub: &mut Hub| {
            hub.queues[slot]
                .as_ref()
                .is_some_and(|q| q.frames.is_empty())
        };
        let (mut hub, _) = self
            .shared
            .frame_arrived
            .wait_timeout_while(hub, timeout, empty)
            .unwrap_or_else(PoisonError::into_inner);
        Ok(!empty(&mut hub))
    }

    fn counters(&self) -> BusCounters {
        let mut hub = self.shared.lock();
        BusCounters {
            rx_dropped: self.queue(&mut hub).dropped,
            ..self.counters
        }
    }
}

impl Drop for InProcessEndpoint {
    fn drop(&mut self) {
        self.shared.lock().queues[self.slot] = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    fn frame(id: u16) -> Frame {
        Frame::data(CanId::standard(id).unwrap(), &[id as u8]).unwrap()
    }

    #[test]
    fn every_endpoint_receives_the_others_frames_but_not_its_own() {
        let bus = InProcessBus::new(8);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        let mut c = bus.endpoint();
        a.send(&frame(1)).unwrap();
        b.send(&frame(2)).unwrap();
        assert_eq!(a.try_receive().unwrap().unwrap().frame, frame(2));
        assert!(a.try_receive().unwrap().is_none());
        assert_eq!(b.try_receive().unwrap().unwrap().frame, frame(1));
        assert_eq!(c.try_receive().unwrap().unwrap().frame, frame(1));
        assert_eq!(c.try_receive().unwrap().unwrap().frame, frame(2));
        assert_eq!(c.counters().received, 2);
        assert_eq!(a.counters().sent, 1);
    }

    #[test]
    fn a_full_queue_drops_for_that_endpoint_only() {
        let bus = InProcessBus::new(2);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        for id in 1..=3 {
            a.send(&frame(id)).unwrap();
        }
        assert_eq!(b.counters().rx_dropped, 1);
        assert_eq!(b.try_receive().unwrap().unwrap().frame, frame(1));
        assert_eq!(b.try_receive().unwrap().unwrap().frame, frame(2));
        assert!(b.try_receive().unwrap().is_none());
    }

    #[test]
    fn waits_wake_on_a_frame_and_time_out_without_one() {
        let bus = InProcessBus::new(8);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        assert!(!b.wait_readable(Duration::from_micros(200)).unwrap());
        let sender = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(5));
            a.send(&frame(7)).unwrap();
        });
        assert!(b.wait_readable(Duration::from_secs(10)).unwrap());
        assert_eq!(b.try_receive().unwrap().unwrap().frame, frame(7));
        sender.join().unwrap();
    }
}
