//! The controller's command broker: how other programs command a running cell without the
//! loop ever noticing.
//!
//! Clients never touch a stream a loop thread publishes on or reads from (those admit only
//! the cell's processes: attaching a port to a service makes iceoryx2 0.9.3 allocate inside
//! the peer's next send or receive). The broker runs in the controller's process on a thread
//! of its own, under normal scheduling, and serves clients on services of its own:
//!
//! - over iceoryx2 (`nerve/<namespace>/command`, `command-ready`, `status`, `reply`, with the
//!   cell's identity), for clients of the cell's own user, in any language iceoryx2 speaks;
//! - over the cell's Unix socket (`commands.group`), for ordinary users in that group, since
//!   iceoryx2 0.9.3 can give nothing to a group ([`socket`] explains).
//!
//! Between the broker and the loop are two lock-free queues ([`queue`]): validated commands
//! in (the loop takes at most [`queue::MAX_PER_TICK`] a tick and never waits), the loop's
//! status and each command's fate out. The rules of who may command and what is accepted are
//! the [`arbiter`]'s, sans-IO; the run's command events go to `events.jsonl` ([`events`]).

pub mod arbiter;
pub mod events;
pub mod queue;
pub mod socket;

use std::collections::HashMap;
use std::os::fd::AsRawFd;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::time::Duration;

use nerve_config::CellConfig;
use nerve_ipc::clients::BrokerPorts;
use nerve_ipc::{CellIdentity, CommandSample, ReplySample, now_ns, reply, status_flags};
use nerve_motion::{CommandKind, Validator};
use serde::Serialize;
use serde_json::json;

use arbiter::{Arbiter, Counts, Decision, Transport};
use events::EventLog;
use queue::{BrokerEnd, Outbound};

/// How long the broker sleeps at most between looks at the loop's queue: the status reaches
/// clients within this of the tick, and an owner's silence is noticed within it.
const WAKE: Duration = Duration::from_micros(500);

/// Refusals one client gets answered in a second at most (the rest are counted). Replies go
/// out on one service every client reads: a client that floods would otherwise push the
/// others' replies out of their buffers (`nerve_ipc::CLIENT_BUFFER`). Servo targets, fire
/// and forget, are answered only when refused; the other answers (queued, started, granted)
/// are bounded by what the loop takes, and always sent.
pub const REPLIES_PER_S: u32 = 1000;

/// Requests read from one client's command slot in a wake at most (a wake every [`WAKE`] at
/// the least: 256 000 a second a client, beyond any loop's use).
const REQUESTS_PER_SLOT: usize = 128;

/// Clients whose replies are counted in a second at most (ids are the clients' own choice).
const COUNTED_CLIENTS: usize = 1024;

/// What the broker did, for controller-status.json.
#[derive(Debug, Clone, Serialize)]
pub struct BrokerReport {
    pub counts: Counts,
    /// Status samples published (iceoryx2), and replies.
    pub status_published: u64,
    pub replies_published: u64,
    /// Socket clients that connected, and those refused (outside the group, or too many).
    pub socket: Option<SocketReport>,
    /// Commands refused because the loop's queue was full.
    pub busy: u64,
    /// Refusals not answered: their client had had its [`REPLIES_PER_S`] this second.
    pub replies_suppressed: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SocketReport {
    pub path: String,
    pub connected: u64,
    pub refused: u64,
    /// Frames socket clients could not take (their buffers full).
    pub dropped: u64,
}

fn alive(pid: u32) -> bool {
    // SAFETY: kill with signal 0 only checks for the process.
    let rc = unsafe { libc::kill(pid as libc::pid_t, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// The cell's identity on the broker's services: its name and loop fingerprint.
pub fn identity(cell: &CellConfig) -> CellIdentity {
    CellIdentity {
        name: cell.name.clone(),
        fingerprint: cell.loop_fingerprint(),
    }
}

/// Serves the cell's clients until `stop`: opens its services (then tells `ready` whether
/// it could), and moves requests to the loop and status to the clients. Events go to
/// `events.jsonl` in `out`. Runs on a thread of its own; allocates freely (it is not the
/// loop).
pub fn serve(
    cell: &CellConfig,
    mut end: BrokerEnd,
    out: Option<&Path>,
    stop: &AtomicBool,
    ready: SyncSender<Result<(), String>>,
) -> Result<BrokerReport, String> {
    let ns = cell.namespace();
    let max = cell.commands.max_clients as usize;
    let opened = (|| {
        let ports = BrokerPorts::open(&ns, &identity(cell), max).map_err(|e| e.to_string())?;
        let server = match &cell.commands.group {
            Some(group) => Some(socket::Server::bind(
                Path::new(&cell.commands.socket_dir),
                &ns,
                group,
                max,
            )?),
            None => None,
        };
        let log = EventLog::create(out, now_ns())
            .map_err(|e| format!("cannot create events.jsonl: {e}"))?;
        Ok::<_, String>((ports, server, log))
    })();
    let (ports, server, mut log) = match opened {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            v
        }
        Err(e) => {
            let _ = ready.send(Err(e.clone()));
            return Err(e);
        }
    };
    log.note(
        now_ns(),
        "broker",
        json!({
            "namespace": ns,
            "max_clients": max,
            "socket": server.as_ref().map(|s| s.path().display().to_string()),
        }),
    );
    // Lockstep runs every process under normal scheduling and a tick may wait up to the
    // lockstep timeout: a client silent for the realtime 100 ms there is most likely one the
    // scheduler kept waiting (nerve run's own script client was taken for lost under CI
    // load, and the cell held).
    let client_timeout_ms = match cell.timing.mode {
        nerve_config::LoopMode::Lockstep => cell
            .commands
            .client_timeout_ms
            .max(cell.plant.lockstep_timeout_s * 1e3),
        nerve_config::LoopMode::Realtime => cell.commands.client_timeout_ms,
    };
    let mut arbiter = Arbiter::new(Validator::from_cell(cell), client_timeout_ms);
    let mut report = BrokerReport {
        counts: Counts::default(),
        status_published: 0,
        replies_published: 0,
        socket: server.as_ref().map(|s| SocketReport {
            path: s.path().display().to_string(),
            connected: 0,
            refused: 0,
            dropped: 0,
        }),
        busy: 0,
        replies_suppressed: 0,
    };
    let mut io = Io {
        ports,
        server,
        log: &mut log,
        report: &mut report,
        reply_index: 0,
        ending: false,
        replies: HashMap::with_capacity(COUNTED_CLIENTS),
        replies_since_ns: now_ns(),
    };
    let mut status_index = 0u64;
    let mut first_slot = 0usize;
    let mut socket_commands = Vec::new();
    let mut fds: Vec<libc::pollfd> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        // Sleep until a client calls or the next look at the loop's queue is due.
        fds.clear();
        fds.push(libc::pollfd {
            fd: io.ports.wake_fd(),
            events: libc::POLLIN,
            revents: 0,
        });
        if let Some(s) = &io.server {
            fds.push(libc::pollfd {
                fd: s.listen_fd(),
                events: libc::POLLIN,
                revents: 0,
            });
            for c in &s.connections {
                fds.push(libc::pollfd {
                    fd: c.fd.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                });
            }
        }
        let ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: WAKE.as_nanos() as libc::c_long,
        };
        // SAFETY: valid pollfds and timespec.
        unsafe { libc::ppoll(fds.as_mut_ptr(), fds.len() as _, &ts, std::ptr::null()) };
        if fds[0].revents != 0 {
            io.ports.drain_wake();
        }
        // A hold of our own the loop had no room for last time.
        end.retry();
        // Requests over iceoryx2: each client's slot in turn, a bounded number from each a
        // wake, so that a client that sends faster than the broker reads keeps it neither
        // from the others nor from the loop's news and the status.
        let slots = io.ports.slots();
        for n in 0..slots {
            let slot = (first_slot + n) % slots;
            for _ in 0..REQUESTS_PER_SLOT {
                let Ok(Some(c)) = io.ports.receive_command(slot) else {
                    break;
                };
                io.handle(&c, Transport::Shared, &mut arbiter, &mut end);
            }
        }
        first_slot = (first_slot + 1) % slots.max(1);
        // Requests over the socket, and its comings and goings.
        if let Some(s) = io.server.as_mut() {
            let (accepted, refused) = s.accept();
            if let Some(r) = io.report.socket.as_mut() {
                r.connected += accepted;
            }
            for (peer, why) in refused {
                io.log.note(
                    now_ns(),
                    "socket_refused",
                    json!({ "pid": peer.pid, "uid": peer.uid, "why": why }),
                );
            }
        }
        let mut i = 0;
        while io.server.as_ref().is_some_and(|s| i < s.connections.len()) {
            socket_commands.clear();
            let s = io.server.as_mut().expect("a server");
            let closed = s.read(i, &mut socket_commands).is_err();
            let peer = s.connections[i].peer;
            for c in &socket_commands {
                let conn = &mut io.server.as_mut().expect("a server").connections[i];
                // A connection speaks for one client: its first command's.
                if *conn.client.get_or_insert(c.client) != c.client {
                    continue;
                }
                let transport = Transport::Socket {
                    pid: peer.pid,
                    uid: peer.uid,
                };
                io.handle(c, transport, &mut arbiter, &mut end);
            }
            let s = io.server.as_mut().expect("a server");
            if closed {
                let conn = s.connections.swap_remove(i);
                if let Some(r) = io.report.socket.as_mut() {
                    r.dropped += conn.dropped;
                }
                if let Some(client) = conn.client
                    && let Some((hold, event)) = arbiter.disconnected(now_ns(), client)
                {
                    io.log.record(now_ns(), &event);
                    end.push_own_hold(hold);
                }
            } else {
                i += 1;
            }
        }
        // An owner that fell silent or died: the cell holds.
        if let Some((hold, event)) = arbiter.check_owner(now_ns(), alive) {
            io.log.record(now_ns(), &event);
            end.push_own_hold(hold);
        }
        // The loop's news.
        while let Some(m) = end.pop() {
            match m {
                Outbound::Status(mut s) => {
                    io.ending = s.flags & (status_flags::ENDING | status_flags::SAFE_STOP) != 0;
                    io.log.seq = s.seq;
                    arbiter.fill(&mut s);
                    s.index = status_index;
                    status_index += 1;
                    if io.ports.publish_status(&s).is_ok() {
                        io.report.status_published += 1;
                    }
                    if let Some(srv) = io.server.as_mut() {
                        srv.broadcast_status(&s);
                    }
                }
                Outbound::Started {
                    client,
                    id,
                    seq,
                    kind,
                } => {
                    let kind = CommandKind::from_code(kind);
                    io.log.started(now_ns(), client, id, kind, seq);
                    // A servo target's start is counted in the status, not answered.
                    if kind == Some(CommandKind::Servo) {
                        continue;
                    }
                    io.reply(&mut ReplySample {
                        client,
                        id,
                        result: reply::STARTED,
                        seq,
                        ..Default::default()
                    });
                }
                Outbound::Refused {
                    client,
                    id,
                    refusal,
                } => {
                    io.log.refused_by_loop(
                        now_ns(),
                        client,
                        id,
                        refusal.reason,
                        refusal.describe(),
                    );
                    io.reply(&mut ReplySample {
                        client,
                        id,
                        result: reply::REFUSED,
                        reason: refusal.reason.code(),
                        index_of: refusal.index,
                        value: refusal.value,
                        bound: refusal.bound,
                        ..Default::default()
                    });
                }
            }
        }
        io.log.flush_window_if_due(now_ns());
    }
    if let (Some(s), Some(r)) = (&io.server, io.report.socket.as_mut()) {
        r.refused = s.refused;
        r.dropped += s.connections.iter().map(|c| c.dropped).sum::<u64>();
    }
    drop(io);
    report.counts = arbiter.counts;
    log.note(
        now_ns(),
        "broker_stopped",
        json!({ "counts": report.counts }),
    );
    log.flush_window(now_ns());
    Ok(report)
}

/// The broker's outputs: its ports, the socket, the event log and its counts.
struct Io<'a> {
    ports: BrokerPorts,
    server: Option<socket::Server>,
    log: &'a mut EventLog,
    report: &'a mut BrokerReport,
    reply_index: u64,
    /// The cell is ending or stopped: no more motions.
    ending: bool,
    /// Refusals answered per client in the second since `replies_since_ns`.
    replies: HashMap<u64, u32>,
    replies_since_ns: u64,
}

impl Io<'_> {
    fn reply(&mut self, r: &mut ReplySample) {
        if r.result == reply::REFUSED && !self.refusal_within_budget(r.client) {
            self.report.replies_suppressed += 1;
            return;
        }
        r.index = self.reply_index;
        r.t_ns = now_ns();
        self.reply_index += 1;
        if self.ports.publish_reply(r).is_ok() {
            self.report.replies_published += 1;
        }
        if let Some(s) = self.server.as_mut() {
            s.reply(r);
        }
    }

    /// Whether `client` may have one more refusal answered this second.
    fn refusal_within_budget(&mut self, client: u64) -> bool {
        let now = now_ns();
        if now.saturating_sub(self.replies_since_ns) >= 1_000_000_000 {
            self.replies.clear();
            self.replies_since_ns = now;
        }
        let room = self.replies.len() < COUNTED_CLIENTS;
        match self.replies.get_mut(&client) {
            Some(n) if *n < REPLIES_PER_S => {
                *n += 1;
                true
            }
            Some(_) => false,
            None if room => {
                self.replies.insert(client, 1);
                true
            }
            None => false,
        }
    }

    /// One request: the arbiter's decision, queued, logged and answered.
    fn handle(
        &mut self,
        c: &CommandSample,
        transport: Transport,
        arbiter: &mut Arbiter,
        end: &mut BrokerEnd,
    ) {
        let now = now_ns();
        let Decision {
            mut reply,
            inbound,
            event,
        } = arbiter.request(now, c, transport, self.ending);
        if let Some(e) = &event {
            self.log.record(now, e);
        }
        if let Some(inbound) = inbound
            && !end.push(inbound)
        {
            // The loop's queue is full: a client sending faster than the loop takes.
            self.report.busy += 1;
            let busy = nerve_motion::Refusal::new(nerve_motion::Reason::Busy);
            arbiter.counts.queued -= 1;
            arbiter.counts.refused += 1;
            reply.result = reply::REFUSED;
            reply.reason = busy.reason.code();
            self.log.record(
                now,
                &arbiter::Event::Refused {
                    client: c.client,
                    id: c.id,
                    kind: c.kind,
                    refusal: busy,
                },
            );
        }
        // A servo target taken is counted in the status, not answered.
        if c.kind == CommandKind::Servo.code() && reply.result == reply::QUEUED {
            return;
        }
        self.reply(&mut reply);
    }
}
