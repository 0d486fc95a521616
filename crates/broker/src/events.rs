//! The run's command events, one JSON object per line in `events.jsonl`: claims, refused
//! claims, releases, lost clients, started commands (servo targets counted, not listed),
//! refused requests (at most [`REFUSALS_PER_S`] a second listed, the rest counted in one
//! line a second, so a client that floods cannot flood the disk).

use std::io::Write;
use std::path::Path;

use nerve_motion::{CommandKind, Reason};
use serde_json::{Value, json};

use crate::arbiter::{Event, Lost, Owner, name_text};

/// Refusals listed per second at most.
pub const REFUSALS_PER_S: u32 = 20;

pub struct EventLog {
    file: Option<std::io::BufWriter<std::fs::File>>,
    /// CLOCK_MONOTONIC at the broker's start: events carry seconds since.
    start_ns: u64,
    window_start_ns: u64,
    listed: u32,
    suppressed: u64,
    /// Servo targets started since the last line about them.
    servo_started: u64,
    /// The newest tick the loop reported.
    pub seq: u64,
}

fn owner_json(o: &Owner) -> Value {
    json!({
        "client": format!("{:016x}", o.client),
        "name": o.name(),
        "pid": o.pid,
        "uid": o.uid,
        "transport": match o.transport {
            crate::arbiter::Transport::Shared => "iceoryx2",
            crate::arbiter::Transport::Socket { .. } => "socket",
        },
    })
}

impl EventLog {
    /// Events into `dir/events.jsonl` (truncated), or nowhere without a directory.
    pub fn create(dir: Option<&Path>, start_ns: u64) -> std::io::Result<Self> {
        let file = match dir {
            Some(d) => Some(std::io::BufWriter::new(std::fs::File::create(
                d.join("events.jsonl"),
            )?)),
            None => None,
        };
        Ok(Self {
            file,
            start_ns,
            window_start_ns: start_ns,
            listed: 0,
            suppressed: 0,
            servo_started: 0,
            seq: 0,
        })
    }

    fn line(&mut self, now_ns: u64, event: &str, mut fields: Value) {
        let Some(file) = self.file.as_mut() else {
            return;
        };
        if let Value::Object(map) = &mut fields {
            map.insert("event".into(), event.into());
            map.insert(
                "t_s".into(),
                json!(now_ns.saturating_sub(self.start_ns) as f64 / 1e9),
            );
            map.insert("seq".into(), json!(self.seq));
        }
        let _ = writeln!(file, "{fields}");
    }

    /// Writes `event` (at `now_ns`).
    pub fn record(&mut self, now_ns: u64, event: &Event) {
        match event {
            Event::Claimed(o) => self.line(now_ns, "claim", json!({ "owner": owner_json(o) })),
            Event::ClaimRefused {
                client,
                pid,
                name,
                holder,
            } => self.line(
                now_ns,
                "claim_refused",
                json!({
                    "client": format!("{client:016x}"),
                    "pid": pid,
                    "name": name_text(name),
                    "held_by": owner_json(holder),
                }),
            ),
            Event::Released(o) => self.line(now_ns, "release", json!({ "owner": owner_json(o) })),
            Event::ClientLost {
                owner,
                why,
                silent_ms,
            } => self.line(
                now_ns,
                "client_lost",
                json!({
                    "owner": owner_json(owner),
                    "why": match why { Lost::Silent => "silent", Lost::Gone => "gone" },
                    "silent_ms": silent_ms,
                }),
            ),
            Event::Refused {
                client,
                id,
                kind,
                refusal,
            } => {
                if !self.listing_refusal(now_ns) {
                    return;
                }
                self.line(
                    now_ns,
                    "refused",
                    json!({
                        "client": format!("{client:016x}"),
                        "id": id,
                        "kind": CommandKind::from_code(*kind).map_or("unknown", CommandKind::name),
                        "reason": refusal.reason.name(),
                        "message": refusal.describe(),
                    }),
                );
            }
        }
    }

    /// A command the loop started at tick `seq` (servo targets are only counted).
    pub fn started(
        &mut self,
        now_ns: u64,
        client: u64,
        id: u64,
        kind: Option<CommandKind>,
        seq: u64,
    ) {
        if kind == Some(CommandKind::Servo) {
            self.servo_started += 1;
            return;
        }
        self.line(
            now_ns,
            "started",
            json!({
                "client": format!("{client:016x}"),
                "id": id,
                "kind": kind.map_or("hold", CommandKind::name),
                "at_seq": seq,
            }),
        );
    }

    /// The loop refused a queued command (late, stale, stopped, cannot plan).
    pub fn refused_by_loop(
        &mut self,
        now_ns: u64,
        client: u64,
        id: u64,
        reason: Reason,
        message: String,
    ) {
        if reason == Reason::Stale {
            // Counted in the status (`stale`); a stream's stale targets would fill the log.
            return;
        }
        if !self.listing_refusal(now_ns) {
            return;
        }
        self.line(
            now_ns,
            "refused",
            json!({
                "client": format!("{client:016x}"),
                "id": id,
                "reason": reason.name(),
                "message": message,
                "by": "loop",
            }),
        );
    }

    /// Whether a refusal at `now_ns` is listed (the first [`REFUSALS_PER_S`] of a second,
    /// the broker's and the loop's together); else it is counted for the summary line.
    fn listing_refusal(&mut self, now_ns: u64) -> bool {
        if now_ns.saturating_sub(self.window_start_ns) >= 1_000_000_000 {
            self.flush_window(now_ns);
        }
        if self.listed >= REFUSALS_PER_S {
            self.suppressed += 1;
            return false;
        }
        self.listed += 1;
        true
    }

    /// The once-a-second summary lines of what was counted, not listed.
    pub fn flush_window(&mut self, now_ns: u64) {
        if self.suppressed > 0 {
            let n = self.suppressed;
            self.line(now_ns, "refusals_not_listed", json!({ "count": n }));
        }
        if self.servo_started > 0 {
            let n = self.servo_started;
            self.line(now_ns, "servo_targets_started", json!({ "count": n }));
        }
        self.suppressed = 0;
        self.servo_started = 0;
        self.listed = 0;
        self.window_start_ns = now_ns;
        if let Some(f) = self.file.as_mut() {
            let _ = f.flush();
        }
    }

    /// [`EventLog::flush_window`] once a second.
    pub fn flush_window_if_due(&mut self, now_ns: u64) {
        if now_ns.saturating_sub(self.window_start_ns) >= 1_000_000_000 {
            self.flush_window(now_ns);
        }
    }

    /// Any other line (the broker's start and end).
    pub fn note(&mut self, now_ns: u64, event: &str, fields: Value) {
        self.line(now_ns, event, fields);
    }
}
