//! Who may command the cell, and what becomes of each request: sans-IO (requests and the
//! time in, replies, commands for the loop and events out), so every rule is a unit test.
//!
//! One commanding client at a time. A client claims control; it keeps it with its commands
//! or keep-alives, and loses it when it releases, falls silent for
//! `commands.client_timeout_ms`, or dies (its socket closes, its process is gone); the cell
//! then holds (the loop decelerates within the motion limits and stays). A second client's
//! claim is refused naming who holds control. A motion request is checked by
//! `nerve_motion::Validator` before anything reaches the loop: refused with its reason, or
//! queued. Read-only clients (status only) send nothing and are always welcome.

use nerve_ipc::{
    CommandSample, MAX_JOINTS, MAX_WAYPOINTS, NAME_BYTES, ReplySample, StatusSample, derivatives,
    reply, source, space,
};
use nerve_motion::{
    Command, CommandKind, Reason, Refusal, Request, RequestSpace, Scaling, Validator,
};

use crate::queue::{ASAP, Inbound};

/// How a client reached the broker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// iceoryx2 (the cell's own user): pid as the client says.
    Shared,
    /// The cell's Unix socket: pid and uid as the kernel says (SO_PEERCRED).
    Socket { pid: u32, uid: u32 },
}

/// The client holding control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Owner {
    pub client: u64,
    pub pid: u32,
    pub uid: Option<u32>,
    pub name: [u8; NAME_BYTES],
    pub transport: Transport,
    /// When it was last heard (CLOCK_MONOTONIC).
    pub heard_ns: u64,
}

impl Owner {
    /// The name as text (for events).
    pub fn name(&self) -> String {
        name_text(&self.name)
    }
}

/// A NUL-padded name as text.
pub fn name_text(name: &[u8; NAME_BYTES]) -> String {
    let end = name.iter().position(|b| *b == 0).unwrap_or(NAME_BYTES);
    String::from_utf8_lossy(&name[..end]).into_owned()
}

/// Why control ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lost {
    /// Silent for longer than the timeout.
    Silent,
    /// Its process is gone, or its socket closed.
    Gone,
}

/// Something for the run's events.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    Claimed(Owner),
    ClaimRefused {
        client: u64,
        pid: u32,
        name: [u8; NAME_BYTES],
        holder: Owner,
    },
    Released(Owner),
    ClientLost {
        owner: Owner,
        why: Lost,
        silent_ms: f64,
    },
    Refused {
        client: u64,
        id: u64,
        kind: u32,
        refusal: Refusal,
    },
}

/// What a request came to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub reply: ReplySample,
    /// For the loop: queue it (a refusal as `Busy` is the caller's if the queue is full).
    pub inbound: Option<Inbound>,
    pub event: Option<Event>,
}

/// Counters of the command side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub requests: u64,
    pub queued: u64,
    pub refused: u64,
    pub claims: u64,
    pub claims_refused: u64,
    pub releases: u64,
    pub clients_lost: u64,
    /// Requests lost between clients and the broker (gaps in a client's own count).
    pub lost: u64,
}

/// The clients the arbiter remembers a count for (each sends `seq` 0, 1, 2, ...).
const REMEMBERED: usize = 64;

pub struct Arbiter {
    validator: Validator,
    timeout_ns: u64,
    owner: Option<Owner>,
    /// (client, next expected seq) of the latest clients.
    seqs: [(u64, u64); REMEMBERED],
    pub counts: Counts,
}

fn refused(c: &CommandSample, refusal: Refusal) -> ReplySample {
    ReplySample {
        client: c.client,
        id: c.id,
        result: reply::REFUSED,
        reason: refusal.reason.code(),
        index_of: refusal.index,
        value: refusal.value,
        bound: refusal.bound,
        ..Default::default()
    }
}

fn answered(c: &CommandSample, result: u32) -> ReplySample {
    ReplySample {
        client: c.client,
        id: c.id,
        result,
        ..Default::default()
    }
}

impl Arbiter {
    pub fn new(validator: Validator, client_timeout_ms: f64) -> Self {
        Self {
            validator,
            timeout_ns: (client_timeout_ms * 1e6).round() as u64,
            owner: None,
            seqs: [(0, 0); REMEMBERED],
            counts: Counts::default(),
        }
    }

    pub fn owner(&self) -> Option<&Owner> {
        self.owner.as_ref()
    }

    /// Counts a gap in `client`'s own sequence numbers as lost requests.
    fn count_gaps(&mut self, client: u64, seq: u64) {
        match self.seqs.iter_mut().find(|(c, _)| *c == client) {
            Some(slot) => {
                self.counts.lost += seq.saturating_sub(slot.1);
                slot.1 = slot.1.max(seq + 1);
            }
            None => {
                // A new client: forget the oldest one.
                self.seqs.rotate_right(1);
                self.seqs[0] = (client, seq + 1);
                self.counts.lost += seq;
            }
        }
    }

    /// A request `c` at `now_ns`; `ending`: the cell takes no more motions.
    pub fn request(
        &mut self,
        now_ns: u64,
        c: &CommandSample,
        transport: Transport,
        ending: bool,
    ) -> Decision {
        self.counts.requests += 1;
        self.count_gaps(c.client, c.seq);
        let decision = |reply, inbound, event| Decision {
            reply,
            inbound,
            event,
        };
        let Some(kind) = CommandKind::from_code(c.kind) else {
            let r = Refusal::at(Reason::UnknownKind, 0, c.kind as f64, 0.0);
            return self.refuse(c, r);
        };
        let (pid, uid) = match transport {
            Transport::Shared => (c.pid, None),
            Transport::Socket { pid, uid } => (pid, Some(uid)),
        };
        let owns = self.owner.is_some_and(|o| o.client == c.client);
        match kind {
            CommandKind::Claim => match self.owner {
                Some(holder) if holder.client != c.client => {
                    self.counts.claims_refused += 1;
                    let mut r = refused(c, Refusal::new(Reason::HeldByOther));
                    r.holder = holder.client;
                    r.holder_pid = holder.pid;
                    r.holder_name = holder.name;
                    decision(
                        r,
                        None,
                        Some(Event::ClaimRefused {
                            client: c.client,
                            pid,
                            name: c.name,
                            holder,
                        }),
                    )
                }
                _ => {
                    self.counts.claims += 1;
                    let owner = Owner {
                        client: c.client,
                        pid,
                        uid,
                        name: c.name,
                        transport,
                        heard_ns: now_ns,
                    };
                    let event = (!owns).then_some(Event::Claimed(owner));
                    self.owner = Some(owner);
                    decision(answered(c, reply::GRANTED), None, event)
                }
            },
            _ if !owns => self.refuse(c, Refusal::new(Reason::NotOwner)),
            CommandKind::KeepAlive => {
                self.heard(now_ns);
                decision(answered(c, reply::QUEUED), None, None)
            }
            CommandKind::Release => {
                let owner = self.owner.take().expect("owns");
                self.counts.releases += 1;
                decision(
                    answered(c, reply::RELEASED),
                    Some(self.hold(now_ns, source::RELEASE, owner.client)),
                    Some(Event::Released(owner)),
                )
            }
            _ => {
                self.heard(now_ns);
                if ending {
                    return self.refuse(c, Refusal::new(Reason::Stopped));
                }
                match self.motion(c, kind) {
                    Ok(command) => {
                        self.counts.queued += 1;
                        decision(
                            answered(c, reply::QUEUED),
                            Some(Inbound {
                                client: c.client,
                                id: c.id,
                                sent_ns: c.sent_ns,
                                brokered_ns: now_ns,
                                at_seq: c.at_seq,
                                source: source::CLIENT,
                                command,
                                generation: 0,
                            }),
                            None,
                        )
                    }
                    Err(r) => self.refuse(c, r),
                }
            }
        }
    }

    fn refuse(&mut self, c: &CommandSample, r: Refusal) -> Decision {
        self.counts.refused += 1;
        Decision {
            reply: refused(c, r),
            inbound: None,
            event: Some(Event::Refused {
                client: c.client,
                id: c.id,
                kind: c.kind,
                refusal: r,
            }),
        }
    }

    fn heard(&mut self, now_ns: u64) {
        if let Some(o) = self.owner.as_mut() {
            o.heard_ns = now_ns;
        }
    }

    fn hold(&self, now_ns: u64, why: u32, client: u64) -> Inbound {
        Inbound {
            client,
            id: 0,
            sent_ns: now_ns,
            brokered_ns: now_ns,
            at_seq: ASAP,
            source: why,
            command: Command::Hold,
            generation: 0,
        }
    }

    /// The request as a motion, or why not.
    fn motion<'c>(&mut self, c: &'c CommandSample, kind: CommandKind) -> Result<Command, Refusal> {
        let space = match c.space {
            space::JOINT => RequestSpace::Joint,
            space::TASK => RequestSpace::Task,
            other => return Err(Refusal::at(Reason::Unsupported, 0, other as f64, 0.0)),
        };
        let count = c.count as usize;
        let points = (c.points as usize).max(1);
        if count > MAX_JOINTS || points > MAX_WAYPOINTS || count * points > c.values.len() {
            return Err(if points > MAX_WAYPOINTS {
                Refusal::at(
                    Reason::TooManyPoints,
                    0,
                    points as f64,
                    MAX_WAYPOINTS as f64,
                )
            } else {
                Refusal::at(Reason::WrongDimension, 0, count as f64, MAX_JOINTS as f64)
            });
        }
        let given = |bit: u32, values: &'c [f64; MAX_JOINTS]| {
            (c.derivatives & bit != 0).then(|| &values[..count.min(MAX_JOINTS)])
        };
        let velocity = given(derivatives::VELOCITY, &c.velocity);
        let acceleration = given(derivatives::ACCELERATION, &c.acceleration);
        let values = match kind {
            CommandKind::Hold | CommandKind::Trajectory => &c.values[..0],
            CommandKind::Waypoints if c.points == 0 => &c.values[..0],
            _ => &c.values[..count * points],
        };
        self.validator.validate(&Request {
            kind,
            space,
            count,
            values,
            velocity,
            acceleration,
            scaling: Scaling {
                velocity: c.velocity_scaling,
                acceleration: c.acceleration_scaling,
            },
        })
    }

    /// Whether the owner is still there at `now_ns` (`alive` says whether a pid runs):
    /// if not, control ends and the cell holds.
    pub fn check_owner(
        &mut self,
        now_ns: u64,
        alive: impl Fn(u32) -> bool,
    ) -> Option<(Inbound, Event)> {
        let o = self.owner?;
        let silent_ns = now_ns.saturating_sub(o.heard_ns);
        let why = if o.pid != 0 && !alive(o.pid) {
            Lost::Gone
        } else if silent_ns > self.timeout_ns {
            Lost::Silent
        } else {
            return None;
        };
        Some(self.lose(now_ns, why))
    }

    /// The owner's connection closed (a socket client): control ends at once.
    pub fn disconnected(&mut self, now_ns: u64, client: u64) -> Option<(Inbound, Event)> {
        self.owner
            .is_some_and(|o| o.client == client)
            .then(|| self.lose(now_ns, Lost::Gone))
    }

    fn lose(&mut self, now_ns: u64, why: Lost) -> (Inbound, Event) {
        let owner = self.owner.take().expect("an owner");
        self.counts.clients_lost += 1;
        (
            self.hold(now_ns, source::CLIENT_LOST, owner.client),
            Event::ClientLost {
                owner,
                why,
                silent_ms: now_ns.saturating_sub(owner.heard_ns) as f64 / 1e6,
            },
        )
    }

    /// The command side's part of a status sample: who holds control, and the counts.
    pub fn fill(&self, s: &mut StatusSample) {
        match self.owner {
            Some(o) => {
                s.owner = o.client;
                s.owner_pid = o.pid;
                s.owner_name = o.name;
            }
            None => {
                s.owner = 0;
                s.owner_pid = 0;
                s.owner_name = [0; NAME_BYTES];
            }
        }
        s.accepted = self.counts.queued;
        s.refused = self.counts.refused;
        s.lost = self.counts.lost;
    }
}
