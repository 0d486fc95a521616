//! The two lock-free queues between the broker's thread and the controller's loop thread.
//!
//! The loop never touches a client-facing service: it takes commands from one single-producer
//! single-consumer queue (at most [`MAX_PER_TICK`] a tick, never waiting) and puts its
//! status and the fate of each command into another (never waiting: a full queue drops the
//! status and counts it). Both are rtrb ring buffers, allocated at start.

use nerve_ipc::StatusSample;
use nerve_motion::{Command, Refusal};

/// Commands the loop takes in one tick at most: a client that floods the broker changes the
/// loop's work by this much, whatever it sends.
pub const MAX_PER_TICK: usize = nerve_config::MAX_COMMANDS_PER_TICK;
/// Commands waiting for the loop (a script's commands wait here for their tick).
pub const INBOUND: usize = 256;
/// Status samples and results waiting for the broker: a second at 1 kHz, over a broker
/// that is late by that much.
pub const OUTBOUND: usize = 1024;
/// `Inbound::at_seq` of a command the loop starts as soon as it takes it.
pub const ASAP: u64 = u64::MAX;

/// A validated command on its way to the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inbound {
    pub client: u64,
    pub id: u64,
    /// When its client sent it and when the broker read it (CLOCK_MONOTONIC).
    pub sent_ns: u64,
    pub brokered_ns: u64,
    /// The tick to start it at, or [`ASAP`].
    pub at_seq: u64,
    /// Why (`nerve_ipc::source`): a client's command, or the broker's hold after a release
    /// or a lost client.
    pub source: u32,
    pub command: Command,
}

/// From the loop to the broker.
// The status makes it 624 bytes: copied into a ring buffer allocated at start (a box would
// allocate on the loop thread).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outbound {
    /// This tick's status (the broker adds who holds control and publishes it).
    Status(StatusSample),
    /// The loop started command `id` (of `nerve_motion::CommandKind` code `kind`) of
    /// `client` at tick `seq`.
    Started {
        client: u64,
        id: u64,
        seq: u64,
        kind: u32,
    },
    /// The loop refused it (late, stale, stopped, cannot plan).
    Refused {
        client: u64,
        id: u64,
        refusal: Refusal,
    },
}

/// The loop's ends of the queues.
pub struct LoopEnd {
    commands: rtrb::Consumer<Inbound>,
    out: rtrb::Producer<Outbound>,
    /// Outbound messages dropped because the broker had not taken the earlier ones.
    pub dropped: u64,
}

/// The broker's ends.
pub struct BrokerEnd {
    pub(crate) commands: rtrb::Producer<Inbound>,
    pub(crate) out: rtrb::Consumer<Outbound>,
}

/// Both queues, empty.
pub fn queues() -> (LoopEnd, BrokerEnd) {
    let (commands_tx, commands_rx) = rtrb::RingBuffer::new(INBOUND);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(OUTBOUND);
    (
        LoopEnd {
            commands: commands_rx,
            out: out_tx,
            dropped: 0,
        },
        BrokerEnd {
            commands: commands_tx,
            out: out_rx,
        },
    )
}

impl LoopEnd {
    /// The next command due at tick `k` (or sooner), if any: one waiting for a later tick
    /// stays at the head of the queue. Call at most [`MAX_PER_TICK`] times a tick.
    pub fn next_due(&mut self, k: u64) -> Option<Inbound> {
        let due = self
            .commands
            .peek()
            .is_ok_and(|c| c.at_seq == ASAP || c.at_seq <= k);
        if due { self.commands.pop().ok() } else { None }
    }

    /// Hands `message` to the broker; dropped (and counted) if the broker is behind.
    pub fn send(&mut self, message: Outbound) {
        if self.out.push(message).is_err() {
            self.dropped += 1;
        }
    }
}

impl BrokerEnd {
    /// Queues a command for the loop; false when the queue is full.
    pub fn push(&mut self, command: Inbound) -> bool {
        self.commands.push(command).is_ok()
    }

    /// The loop's next message, if any.
    pub fn pop(&mut self) -> Option<Outbound> {
        self.out.pop().ok()
    }
}
