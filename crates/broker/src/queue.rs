//! The lock-free queues between the broker's thread and the controller's loop thread.
//!
//! The loop never touches a client-facing service: it takes commands from single-producer
//! single-consumer queues (at most [`MAX_PER_TICK`] a tick, never waiting) and puts its
//! status and the fate of each command into another (never waiting: a full queue drops the
//! status and counts it). All are rtrb ring buffers, allocated at start.
//!
//! Holds have a queue of their own, which the loop reads first: a client that fills the
//! command queue (a flood, a script's scheduled moves) can neither delay nor crowd out the
//! hold of a release, of a lost client or its own. Each such hold starts a new generation,
//! and a queued command of an older generation is superseded when the loop comes to it:
//! after a hold, nothing sent before it moves the arm. (A hold a script schedules for a
//! later tick is one of the script's commands, queued and started in order with them.)

use nerve_ipc::StatusSample;
use nerve_motion::{Command, Refusal};

/// Commands the loop takes in one tick at most: a client that floods the broker changes the
/// loop's work by this much, whatever it sends.
pub const MAX_PER_TICK: usize = nerve_config::MAX_COMMANDS_PER_TICK;
/// Commands waiting for the loop (a script's commands wait here for their tick).
pub const INBOUND: usize = 256;
/// Holds waiting for the loop (it takes one a tick at the least).
pub const HOLDS: usize = 16;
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
    /// The holds queued before it (stamped by [`BrokerEnd::push`]).
    pub generation: u64,
}

/// From the loop to the broker.
// The status makes it 632 bytes: copied into a ring buffer allocated at start (a box would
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
    holds: rtrb::Consumer<Inbound>,
    out: rtrb::Producer<Outbound>,
    /// The newest hold's generation taken.
    generation: u64,
    /// Outbound messages dropped because the broker had not taken the earlier ones.
    pub dropped: u64,
}

/// The broker's ends.
pub struct BrokerEnd {
    pub(crate) commands: rtrb::Producer<Inbound>,
    holds: rtrb::Producer<Inbound>,
    pub(crate) out: rtrb::Consumer<Outbound>,
    /// Holds queued so far.
    generation: u64,
    /// The broker's own hold (a release, a lost client) the hold queue had no room for.
    deferred: Option<Inbound>,
}

/// All queues, empty.
pub fn queues() -> (LoopEnd, BrokerEnd) {
    let (commands_tx, commands_rx) = rtrb::RingBuffer::new(INBOUND);
    let (holds_tx, holds_rx) = rtrb::RingBuffer::new(HOLDS);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(OUTBOUND);
    (
        LoopEnd {
            commands: commands_rx,
            holds: holds_rx,
            out: out_tx,
            generation: 0,
            dropped: 0,
        },
        BrokerEnd {
            commands: commands_tx,
            holds: holds_tx,
            out: out_rx,
            generation: 0,
            deferred: None,
        },
    )
}

impl LoopEnd {
    /// The next command due at tick `k` (or sooner), if any: a hold first; then the head of
    /// the command queue if it is due or superseded (see [`LoopEnd::superseded`]), while one
    /// waiting for a later tick stays at the head. Call at most [`MAX_PER_TICK`] times a
    /// tick.
    pub fn next_due(&mut self, k: u64) -> Option<Inbound> {
        if let Ok(hold) = self.holds.pop() {
            self.generation = hold.generation;
            return Some(hold);
        }
        let generation = self.generation;
        let due = self
            .commands
            .peek()
            .is_ok_and(|c| c.generation < generation || c.at_seq == ASAP || c.at_seq <= k);
        if due { self.commands.pop().ok() } else { None }
    }

    /// Whether a hold came after `command` was queued: it must not start.
    pub fn superseded(&self, command: &Inbound) -> bool {
        command.generation < self.generation
    }

    /// Hands `message` to the broker; dropped (and counted) if the broker is behind.
    pub fn send(&mut self, message: Outbound) {
        if self.out.push(message).is_err() {
            self.dropped += 1;
        }
    }
}

impl BrokerEnd {
    /// Queues a command for the loop, a hold for now in the hold queue (starting a new
    /// generation); false when its queue is full. A hold scheduled for a later tick (a
    /// script's) waits in the command queue in its order, like the script's other commands,
    /// and supersedes none of them.
    pub fn push(&mut self, mut command: Inbound) -> bool {
        if command.command == Command::Hold && command.at_seq == ASAP {
            command.generation = self.generation + 1;
            if self.holds.push(command).is_err() {
                return false;
            }
            self.generation += 1;
            true
        } else {
            command.generation = self.generation;
            self.commands.push(command).is_ok()
        }
    }

    /// Queues a hold of the broker's own (a release, a lost client): never refused; with
    /// the hold queue full it waits for [`BrokerEnd::retry`] (a newer one replacing it).
    pub fn push_own_hold(&mut self, hold: Inbound) {
        if !self.push(hold) {
            self.deferred = Some(hold);
        }
    }

    /// Queues the deferred hold, if there is one and now room.
    pub fn retry(&mut self) {
        if let Some(hold) = self.deferred.take() {
            self.push_own_hold(hold);
        }
    }

    /// The loop's next message, if any.
    pub fn pop(&mut self) -> Option<Outbound> {
        self.out.pop().ok()
    }
}
