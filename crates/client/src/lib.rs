//! Command a running nerve cell from another program.
//!
//! A [`Client`] joins a cell by its namespace (over iceoryx2, as the cell's own user) or by
//! the cell's Unix socket (as a member of `commands.group`), reads its status (the measured
//! state, the reference, the active motion, who holds control) and, once it has claimed
//! control, commands it: [`Client::move_to`], [`Client::waypoints`], [`Client::servo`],
//! [`Client::run_trajectory`], [`Client::hold`], [`Client::release`]. A motion command
//! returns a [`Pending`] to wait on with a timeout.
//!
//! Control is kept by the program's own calls: every command, and the keep-alives that
//! [`Client::keep_alive`], [`Pending::wait`] and [`Client::state`] send when one is due. A
//! program that stops calling for `commands.client_timeout_ms` (default 100 ms) loses
//! control and the cell holds, as it does when the program dies: no thread keeps a hung
//! program in control. Read-only clients ([`Client::read_only`]) take no command slot.
//!
//! ```no_run
//! use std::time::Duration;
//! use nerve_client::{Client, MoveOptions, Target};
//!
//! let mut cell = Client::connect("paper-two-link", "example")?;
//! cell.claim(Duration::from_secs(1))?;
//! cell.move_to(Target::Task(&[0.9, 1.1]), MoveOptions::default())?
//!     .wait(Duration::from_secs(5))?;
//! cell.release()?;
//! # Ok::<(), nerve_client::Error>(())
//! ```
//!
//! Every error is one [`Error`]: the cell is not there, is another cell, has no room, refused
//! a command (with its reason and numbers), or did not answer in time.

mod socket;

use std::path::Path;
use std::time::{Duration, Instant};

use nerve_config::CellConfig;
use nerve_ipc::clients::{ClientOpenError, ClientPorts};
use nerve_ipc::{
    CellIdentity, CommandSample, MAX_JOINTS, MAX_WAYPOINTS, NAME_BYTES, ReplySample, StatusSample,
    derivatives, now_ns, reply, space, status_flags,
};
use nerve_motion::{CommandKind, Phase, Reason, Refusal};

/// A target: joint angles (rad, one per joint) or the planar end-effector position (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target<'a> {
    Joints(&'a [f64]),
    Task(&'a [f64]),
}

impl Target<'_> {
    fn space(&self) -> u32 {
        match self {
            Target::Joints(_) => space::JOINT,
            Target::Task(_) => space::TASK,
        }
    }

    fn values(&self) -> &[f64] {
        match self {
            Target::Joints(v) | Target::Task(v) => v,
        }
    }
}

/// Fractions (0, 1] of the cell's motion limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveOptions {
    pub velocity_scaling: f64,
    pub acceleration_scaling: f64,
}

impl Default for MoveOptions {
    fn default() -> Self {
        Self {
            velocity_scaling: 1.0,
            acceleration_scaling: 1.0,
        }
    }
}

/// Who holds control of a cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    pub client: u64,
    pub pid: u32,
    pub name: String,
}

fn name_of(bytes: &[u8; NAME_BYTES]) -> String {
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(NAME_BYTES);
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// Why something failed.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// Nothing serves commands under this namespace (no cell runs there).
    NoCell { namespace: String },
    /// The namespace runs another cell than the one asked for; the message names both.
    OtherCell(String),
    /// The cell serves no more clients (`commands.max_clients`), or refused this user.
    NoRoom(String),
    /// The cell refused a request: the reason and its numbers, and who holds control when
    /// that is the reason.
    Refused {
        reason: Reason,
        message: String,
        holder: Option<Holder>,
    },
    /// Control ended (released, or lost to silence) before this request.
    NotInControl,
    /// The motion was replaced by another command before it was done.
    Superseded { by: u64 },
    /// The cell ended its run or stopped (a safe stop) before the motion was done.
    Stopped,
    /// No answer in time: what was awaited.
    Timeout(&'static str),
    /// The transport failed.
    Transport(String),
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::NoCell { namespace } => write!(
                f,
                "no cell in namespace {namespace}: nothing serves its commands (is it running?)"
            ),
            Error::OtherCell(m) | Error::NoRoom(m) | Error::Transport(m) => f.write_str(m),
            Error::Refused {
                reason,
                message,
                holder,
            } => {
                write!(f, "refused ({}): {message}", reason.name())?;
                if let Some(h) = holder {
                    write!(
                        f,
                        ": held by {} (pid {}, client {:016x})",
                        h.name, h.pid, h.client
                    )?;
                }
                Ok(())
            }
            Error::NotInControl => f.write_str("this client does not hold control of the cell"),
            Error::Superseded { by } => write!(f, "replaced by command {by} before it was done"),
            Error::Stopped => f.write_str("the cell ended its run or stopped first"),
            Error::Timeout(what) => write!(f, "no {what} in time"),
        }
    }
}

impl std::error::Error for Error {}

impl From<ClientOpenError> for Error {
    fn from(e: ClientOpenError) -> Self {
        match e {
            ClientOpenError::NoCell { namespace } => Error::NoCell { namespace },
            ClientOpenError::Full { .. } => Error::NoRoom(e.to_string()),
            ClientOpenError::Open(o @ nerve_ipc::OpenError::OtherCell { .. }) => {
                Error::OtherCell(o.to_string())
            }
            ClientOpenError::Open(o) => Error::Transport(o.to_string()),
        }
    }
}

/// The cell's newest status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status(pub StatusSample);

impl Status {
    /// The tick.
    pub fn seq(&self) -> u64 {
        self.0.seq
    }
    pub fn q(&self) -> &[f64] {
        &self.0.q[..self.joints()]
    }
    pub fn dq(&self) -> &[f64] {
        &self.0.dq[..self.joints()]
    }
    /// Whether the controller works in task space (else joint space): the space of
    /// [`Status::position`] and the reference, and the one a servo target's velocity and
    /// acceleration must be given in.
    pub fn task_space(&self) -> bool {
        self.0.space == space::TASK
    }

    /// The arm and the reference in the controller's space.
    pub fn position(&self) -> &[f64] {
        &self.0.p[..self.dim()]
    }
    pub fn reference(&self) -> &[f64] {
        &self.0.ref_p[..self.dim()]
    }
    pub fn reference_velocity(&self) -> &[f64] {
        &self.0.ref_v[..self.dim()]
    }
    /// |e| as the controller measures it (m or rad).
    pub fn error(&self) -> f64 {
        self.0.error
    }
    pub fn phase(&self) -> Option<Phase> {
        Phase::from_code(self.0.phase)
    }
    /// The active command and how far it is (NaN while the trajectory plays).
    pub fn command(&self) -> u64 {
        self.0.command
    }
    pub fn progress(&self) -> f64 {
        self.0.progress
    }
    pub fn done(&self) -> bool {
        self.0.flags & status_flags::DONE != 0
    }
    pub fn ending(&self) -> bool {
        self.0.flags & status_flags::ENDING != 0
    }
    pub fn safe_stop(&self) -> bool {
        self.0.flags & status_flags::SAFE_STOP != 0
    }
    /// Who holds control, if anyone.
    pub fn holder(&self) -> Option<Holder> {
        (self.0.owner != 0).then(|| Holder {
            client: self.0.owner,
            pid: self.0.owner_pid,
            name: name_of(&self.0.owner_name),
        })
    }
    fn joints(&self) -> usize {
        (self.0.joints as usize).min(MAX_JOINTS)
    }
    fn dim(&self) -> usize {
        (self.0.dim as usize).min(MAX_JOINTS)
    }
}

/// How the client reaches the cell.
enum Link {
    Shared(Box<ClientPorts>),
    Socket(socket::Connection),
}

/// One client of one cell.
pub struct Client {
    link: Link,
    id: u64,
    seq: u64,
    next_id: u64,
    name: [u8; NAME_BYTES],
    latest: Option<StatusSample>,
    replies: Vec<ReplySample>,
    in_control: bool,
    last_sent: Instant,
    keep_alive_every: Duration,
}

/// A random client id (never 0).
fn random_id() -> u64 {
    let mut bytes = [0u8; 8];
    if std::fs::File::open("/dev/urandom")
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut bytes))
        .is_err()
    {
        let t = Instant::now().elapsed().as_nanos() as u64;
        bytes = (t ^ u64::from(std::process::id()).rotate_left(32)).to_le_bytes();
    }
    u64::from_le_bytes(bytes) | 1
}

/// How often a client in control sends a keep-alive when it sends nothing else: well
/// inside the cell's default 100 ms timeout.
pub const KEEP_ALIVE: Duration = Duration::from_millis(25);

impl Client {
    fn with(link: Link, name: &str) -> Self {
        let mut n = [0u8; NAME_BYTES];
        let bytes = name.as_bytes();
        n[..bytes.len().min(NAME_BYTES)].copy_from_slice(&bytes[..bytes.len().min(NAME_BYTES)]);
        Self {
            link,
            id: random_id(),
            seq: 0,
            next_id: 1,
            name: n,
            latest: None,
            replies: Vec::new(),
            in_control: false,
            last_sent: Instant::now(),
            keep_alive_every: KEEP_ALIVE,
        }
    }

    /// Joins whichever cell runs in `namespace`, over iceoryx2 (the cell's own user), as a
    /// client that may command; `name` says who it is to others (and in the run's events).
    pub fn connect(namespace: &str, name: &str) -> Result<Self, Error> {
        Ok(Self::with(
            Link::Shared(Box::new(ClientPorts::open(namespace, None, true)?)),
            name,
        ))
    }

    /// Joins the cell `cell` (its namespace), refused when the namespace runs another cell.
    pub fn connect_cell(cell: &CellConfig, name: &str) -> Result<Self, Error> {
        let identity = CellIdentity {
            name: cell.name.clone(),
            fingerprint: cell.loop_fingerprint(),
        };
        Ok(Self::with(
            Link::Shared(Box::new(ClientPorts::open(
                &cell.namespace(),
                Some(&identity),
                true,
            )?)),
            name,
        ))
    }

    /// Joins the cell in `namespace` to read its status only: no command slot taken.
    pub fn read_only(namespace: &str) -> Result<Self, Error> {
        Ok(Self::with(
            Link::Shared(Box::new(ClientPorts::open(namespace, None, false)?)),
            "",
        ))
    }

    /// Joins a cell through its Unix socket (`<commands.socket_dir>/<namespace>.sock`): the
    /// way for a user in the cell's `commands.group`.
    pub fn connect_socket(path: &Path, name: &str) -> Result<Self, Error> {
        Ok(Self::with(
            Link::Socket(socket::Connection::open(path)?),
            name,
        ))
    }

    /// This client's id (what the cell's events and status call it).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Whether this client holds control, as far as it knows.
    pub fn in_control(&self) -> bool {
        self.in_control
    }

    /// Reads what has arrived: the newest status, and this client's replies.
    fn pump(&mut self) -> Result<(), Error> {
        let id = self.id;
        match &mut self.link {
            Link::Shared(p) => {
                while let Some(s) = p
                    .receive_status()
                    .map_err(|e| Error::Transport(e.to_string()))?
                {
                    self.latest = Some(s);
                }
                while let Some(r) = p
                    .receive_reply()
                    .map_err(|e| Error::Transport(e.to_string()))?
                {
                    if r.client == id {
                        self.replies.push(r);
                    }
                }
            }
            Link::Socket(c) => {
                let (status, replies) = c.receive()?;
                if status.is_some() {
                    self.latest = status;
                }
                self.replies
                    .extend(replies.into_iter().filter(|r| r.client == id));
            }
        }
        if let Some(s) = &self.latest
            && self.in_control
            && s.owner != self.id
            && s.index > 0
            && self.last_sent.elapsed() > Duration::from_millis(50)
        {
            // The cell says someone else (or no one) holds control: this client lost it.
            self.in_control = false;
        }
        Ok(())
    }

    fn send(&mut self, mut c: CommandSample) -> Result<u64, Error> {
        c.client = self.id;
        c.seq = self.seq;
        if c.id == 0 {
            c.id = self.next_id;
            self.next_id += 1;
        }
        c.pid = std::process::id();
        c.name = self.name;
        c.sent_ns = now_ns();
        if c.at_seq == 0 {
            c.at_seq = u64::MAX;
        }
        match &mut self.link {
            Link::Shared(p) => p.send(&c).map_err(|e| Error::Transport(e.to_string()))?,
            Link::Socket(s) => s.send(&c)?,
        }
        self.seq += 1;
        self.last_sent = Instant::now();
        Ok(c.id)
    }

    /// Sends a keep-alive if one is due (in control and silent for [`KEEP_ALIVE`]).
    fn keep_alive_if_due(&mut self) -> Result<(), Error> {
        if self.in_control && self.last_sent.elapsed() >= self.keep_alive_every {
            self.send(CommandSample {
                kind: CommandKind::KeepAlive.code(),
                ..Default::default()
            })?;
        }
        Ok(())
    }

    /// Keeps control: a keep-alive now.
    pub fn keep_alive(&mut self) -> Result<(), Error> {
        self.send(CommandSample {
            kind: CommandKind::KeepAlive.code(),
            ..Default::default()
        })?;
        self.pump()
    }

    /// The newest status without waiting (`None` before the first has arrived).
    pub fn status(&mut self) -> Result<Option<Status>, Error> {
        self.pump()?;
        self.keep_alive_if_due()?;
        Ok(self.latest.map(Status))
    }

    /// The newest status, waiting up to `timeout` for the first.
    pub fn state(&mut self, timeout: Duration) -> Result<Status, Error> {
        let until = Instant::now() + timeout;
        loop {
            if let Some(s) = self.status()? {
                return Ok(s);
            }
            if Instant::now() > until {
                return Err(Error::Timeout("status from the cell"));
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    /// Waits for this client's reply to request `id` that `done` accepts.
    fn reply_to(
        &mut self,
        id: u64,
        timeout: Duration,
        done: impl Fn(&ReplySample) -> bool,
    ) -> Result<ReplySample, Error> {
        let until = Instant::now() + timeout;
        loop {
            self.pump()?;
            if let Some(i) = self
                .replies
                .iter()
                .position(|r| r.id == id && (done(r) || r.result == reply::REFUSED))
            {
                let r = self.replies.remove(i);
                if r.result == reply::REFUSED {
                    return Err(refused(&r));
                }
                return Ok(r);
            }
            if Instant::now() > until {
                return Err(Error::Timeout("answer from the cell"));
            }
            self.keep_alive_if_due()?;
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Takes control (refused, naming the holder, when another client has it).
    pub fn claim(&mut self, timeout: Duration) -> Result<(), Error> {
        let id = self.send(CommandSample {
            kind: CommandKind::Claim.code(),
            ..Default::default()
        })?;
        self.reply_to(id, timeout, |r| r.result == reply::GRANTED)?;
        self.in_control = true;
        Ok(())
    }

    /// Gives control back: the cell holds.
    pub fn release(&mut self) -> Result<(), Error> {
        let id = self.send(CommandSample {
            kind: CommandKind::Release.code(),
            ..Default::default()
        })?;
        self.in_control = false;
        self.reply_to(id, Duration::from_secs(1), |r| r.result == reply::RELEASED)?;
        Ok(())
    }

    fn motion(&mut self, c: CommandSample) -> Result<Pending<'_>, Error> {
        let id = self.send(c)?;
        self.reply_to(id, Duration::from_secs(1), |r| r.result == reply::QUEUED)?;
        Ok(Pending { client: self, id })
    }

    /// To `target`, arriving at rest within the cell's limits (scaled by `options`).
    pub fn move_to(
        &mut self,
        target: Target<'_>,
        options: MoveOptions,
    ) -> Result<Pending<'_>, Error> {
        let mut c = command(CommandKind::Move, options);
        put(&mut c, target.space(), &[target.values()])?;
        self.motion(c)
    }

    /// Through `points` in turn (all in one space), at rest at each.
    pub fn waypoints(
        &mut self,
        points: &[Target<'_>],
        options: MoveOptions,
    ) -> Result<Pending<'_>, Error> {
        let mut c = command(CommandKind::Waypoints, options);
        let space = points.first().map_or(0, Target::space);
        if points.iter().any(|p| p.space() != space) {
            return Err(Error::Refused {
                reason: Reason::Unsupported,
                message: "every waypoint in one space (joints or task)".into(),
                holder: None,
            });
        }
        let values: Vec<&[f64]> = points.iter().map(Target::values).collect();
        put(&mut c, space, &values)?;
        self.motion(c)
    }

    /// The newest of a stream of targets on a path (send them at any rate up to the loop's),
    /// with the path's `velocity` and `acceleration` there where given (in the cell's own
    /// space; as many values as the target). The cell carries each target on along them to
    /// the tick it takes it and meets the path `commands.servo_lookahead_ms` on: give both
    /// and the reference follows the path itself, between targets too. Does not wait:
    /// refusals (a stale target, one outside the limits) show in [`Client::refusals`] and
    /// the status's counts.
    pub fn servo(
        &mut self,
        target: Target<'_>,
        velocity: Option<&[f64]>,
        acceleration: Option<&[f64]>,
    ) -> Result<(), Error> {
        let mut c = command(CommandKind::Servo, MoveOptions::default());
        put(&mut c, target.space(), &[target.values()])?;
        let n = target.values().len();
        for (name, values, into, bit) in [
            ("velocity", velocity, &mut c.velocity, derivatives::VELOCITY),
            (
                "acceleration",
                acceleration,
                &mut c.acceleration,
                derivatives::ACCELERATION,
            ),
        ] {
            if let Some(v) = values {
                if v.len() != n {
                    return Err(Error::Refused {
                        reason: Reason::WrongDimension,
                        message: format!("the {name} has {} values, the target {n}", v.len()),
                        holder: None,
                    });
                }
                into[..n].copy_from_slice(v);
                c.derivatives |= bit;
            }
        }
        self.send(c)?;
        // Replies to servo targets pile up; keep only the refusals' latest.
        self.pump()?;
        self.replies.retain(|r| r.result == reply::REFUSED);
        if self.replies.len() > 64 {
            self.replies.drain(..self.replies.len() - 64);
        }
        Ok(())
    }

    /// The cell's own trajectory, approached from where the arm is.
    pub fn run_trajectory(&mut self, options: MoveOptions) -> Result<Pending<'_>, Error> {
        self.motion(command(CommandKind::Trajectory, options))
    }

    /// Decelerate within the limits and stay.
    pub fn hold(&mut self) -> Result<Pending<'_>, Error> {
        self.motion(command(CommandKind::Hold, MoveOptions::default()))
    }

    /// A command for tick `at_seq` of the run (a script's: the loop starts it then). Waits
    /// for the broker to queue it.
    pub fn scheduled(
        &mut self,
        kind: CommandKind,
        space: u32,
        points: &[&[f64]],
        options: MoveOptions,
        at_seq: u64,
    ) -> Result<u64, Error> {
        let mut c = command(kind, options);
        if !points.is_empty() {
            put(&mut c, space, points)?;
        }
        c.at_seq = at_seq;
        let id = self.send(c)?;
        self.reply_to(id, Duration::from_secs(1), |r| r.result == reply::QUEUED)?;
        Ok(id)
    }

    /// Replies that refused this client's servo targets (and other requests nobody waited
    /// for), oldest first.
    pub fn refusals(&mut self) -> Result<Vec<(u64, Error)>, Error> {
        self.pump()?;
        let (refused_now, rest): (Vec<_>, Vec<_>) = self
            .replies
            .drain(..)
            .partition(|r| r.result == reply::REFUSED);
        self.replies = rest;
        Ok(refused_now.iter().map(|r| (r.id, refused(r))).collect())
    }
}

fn command(kind: CommandKind, options: MoveOptions) -> CommandSample {
    CommandSample {
        kind: kind.code(),
        velocity_scaling: options.velocity_scaling,
        acceleration_scaling: options.acceleration_scaling,
        ..Default::default()
    }
}

/// Writes `points` (each of the same length) into a command.
fn put(c: &mut CommandSample, space: u32, points: &[&[f64]]) -> Result<(), Error> {
    let count = points.first().map_or(0, |p| p.len());
    if points.len() > MAX_WAYPOINTS {
        return Err(Error::Refused {
            reason: Reason::TooManyPoints,
            message: format!("{} points, at most {MAX_WAYPOINTS}", points.len()),
            holder: None,
        });
    }
    if count > MAX_JOINTS || points.iter().any(|p| p.len() != count) {
        return Err(Error::Refused {
            reason: Reason::WrongDimension,
            message: "every point needs the same number of values, at most 8".into(),
            holder: None,
        });
    }
    c.space = space;
    c.count = count as u32;
    c.points = points.len() as u32;
    for (i, p) in points.iter().enumerate() {
        c.values[i * count..(i + 1) * count].copy_from_slice(p);
    }
    Ok(())
}

fn refused(r: &ReplySample) -> Error {
    let Some(reason) = Reason::from_code(r.reason) else {
        return Error::Transport(format!("a refusal with unknown reason code {}", r.reason));
    };
    let message = Refusal {
        reason,
        index: r.index_of,
        value: r.value,
        bound: r.bound,
    }
    .describe();
    match reason {
        Reason::NotOwner => Error::NotInControl,
        _ => Error::Refused {
            reason,
            message,
            holder: (reason == Reason::HeldByOther).then(|| Holder {
                client: r.holder,
                pid: r.holder_pid,
                name: name_of(&r.holder_name),
            }),
        },
    }
}

/// A motion the cell took: wait for it to be done.
pub struct Pending<'a> {
    client: &'a mut Client,
    id: u64,
}

impl Pending<'_> {
    /// The command's id.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Waits up to `timeout` for the motion to be done (its generator finished, the error
    /// within `motion.tolerance`), keeping control meanwhile. Fails when the cell refused
    /// it at the loop, replaced it by another command, stopped, or took longer.
    pub fn wait(self, timeout: Duration) -> Result<Status, Error> {
        let client = self.client;
        let until = Instant::now() + timeout;
        // The tick the loop started it at: the status and the replies travel apart, so a
        // status of an earlier tick (the motion it replaced still active) can come after the
        // reply and says nothing of this motion.
        let mut started: Option<u64> = None;
        loop {
            client.pump()?;
            if let Some(i) = client.replies.iter().position(|r| r.id == self.id) {
                let r = client.replies.remove(i);
                match r.result {
                    reply::REFUSED => return Err(refused(&r)),
                    reply::STARTED => started = Some(r.seq),
                    _ => {}
                }
                continue;
            }
            let started = started.is_some_and(|seq| client.latest.is_some_and(|s| s.seq >= seq));
            if let Some(s) = client.latest.map(Status) {
                let ours = s.0.command == self.id && s.0.command_client == client.id;
                if started && ours && s.done() {
                    return Ok(s);
                }
                if started && !ours && s.0.command != 0 {
                    return Err(Error::Superseded { by: s.0.command });
                }
                if s.safe_stop() || (s.ending() && !ours) {
                    return Err(Error::Stopped);
                }
                if started && !ours && !client.in_control {
                    return Err(Error::NotInControl);
                }
            }
            if Instant::now() > until {
                return Err(Error::Timeout("end of the motion"));
            }
            client.keep_alive_if_due()?;
            std::thread::sleep(Duration::from_micros(500));
        }
    }
}
