//! The cell's Unix socket: how users other than the cell's own command it.
//!
//! iceoryx2 0.9.3 makes every file and shared-memory segment it creates owner-only (0400
//! static configs, 0700 segments and event sockets; nothing in its config or builders
//! changes that), and creates new connection segments owner-only whenever a peer attaches,
//! so its services cannot be opened to a group. The broker therefore serves a second
//! transport: a `SOCK_SEQPACKET` Unix socket at `<commands.socket_dir>/<namespace>.sock`,
//! owned by the cell's user and `commands.group`, mode 0660, in a directory others may
//! enter. The kernel lets only the group (and the owner) connect; the broker checks each
//! peer's credentials again (SO_PEERCRED: uid, gid, pid, and its supplementary groups) and
//! takes the pid and uid for who holds control from the kernel, not the client. The same
//! wire samples travel in frames of an 8-byte header (tag, length) and the sample's bytes.
//! Every call is non-blocking: a client that stops reading misses status samples (counted),
//! it never holds the broker up.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};

use nerve_ipc::frames::{
    HEADER, TAG_COMMAND, TAG_REFUSED, TAG_REPLY, TAG_STATUS, bytes_of, frame, parse, sample_of,
};
use nerve_ipc::{CommandSample, ReplySample, StatusSample};

/// Who is at the other end of a connection, as the kernel says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Peer {
    pub pid: u32,
    pub uid: u32,
    pub gid: u32,
}

fn peer_of(fd: RawFd) -> io::Result<Peer> {
    let mut cred = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: a valid socket and a ucred-sized buffer.
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&mut cred as *mut libc::ucred).cast(),
            &mut len,
        )
    };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(Peer {
        pid: cred.pid as u32,
        uid: cred.uid,
        gid: cred.gid,
    })
}

/// Whether `peer` may command a cell of user `owner_uid` and group `gid`: root, the owner,
/// or a member of the group (its gid, or a supplementary group from /proc).
pub fn admitted(peer: &Peer, owner_uid: u32, gid: u32) -> bool {
    if peer.uid == 0 || peer.uid == owner_uid || peer.gid == gid {
        return true;
    }
    std::fs::read_to_string(format!("/proc/{}/status", peer.pid))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Groups:"))
                .map(|g| g.split_whitespace().any(|x| x.parse() == Ok(gid)))
        })
        .unwrap_or(false)
}

/// The connection closed (the client went away, or its socket failed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Closed;

/// One connected client.
pub struct Connection {
    pub fd: OwnedFd,
    pub peer: Peer,
    /// The client id of its first command (its later ones must carry it).
    pub client: Option<u64>,
    /// Frames it could not take (its buffer full).
    pub dropped: u64,
}

/// The listening socket.
pub struct Server {
    fd: OwnedFd,
    path: PathBuf,
    gid: u32,
    owner_uid: u32,
    max: usize,
    pub connections: Vec<Connection>,
    pub refused: u64,
    buf: Vec<u8>,
}

fn cvt(rc: libc::c_int) -> io::Result<libc::c_int> {
    if rc < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(rc)
    }
}

impl Server {
    /// Listens at `dir/<namespace>.sock` for members of `group`, `max` at once.
    pub fn bind(dir: &Path, namespace: &str, group: &str, max: usize) -> Result<Self, String> {
        let gid = nix::unistd::Group::from_name(group)
            .map_err(|e| format!("cannot look up group {group:?}: {e}"))?
            .ok_or_else(|| format!("commands.group: no group {group:?} on this machine"))?
            .gid
            .as_raw();
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        use std::os::unix::fs::PermissionsExt;
        // Others must reach the socket: the directory is searchable (its own files are not
        // writable by them).
        let meta = std::fs::metadata(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        if meta.permissions().mode() & 0o011 == 0 {
            std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755))
                .map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        let path = dir.join(format!("{namespace}.sock"));
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(format!("{}: {e}", path.display())),
        }
        let c_path = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| format!("{} holds a NUL byte", path.display()))?;
        let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
        addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
        let bytes = c_path.as_bytes_with_nul();
        if bytes.len() > addr.sun_path.len() {
            return Err(format!("{}: too long for a Unix socket", path.display()));
        }
        for (d, s) in addr.sun_path.iter_mut().zip(bytes) {
            *d = *s as libc::c_char;
        }
        // SAFETY: plain socket calls with valid arguments; the fd is owned right away.
        let fd = unsafe {
            let raw = cvt(libc::socket(
                libc::AF_UNIX,
                libc::SOCK_SEQPACKET | libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC,
                0,
            ))
            .map_err(|e| format!("socket: {e}"))?;
            OwnedFd::from_raw_fd(raw)
        };
        // Owner-only until the group and mode are set: no one else connects in between.
        let old = unsafe { libc::umask(0o177) };
        let bound = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&addr as *const libc::sockaddr_un).cast(),
                std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t,
            )
        };
        unsafe { libc::umask(old) };
        cvt(bound).map_err(|e| format!("cannot bind {}: {e}", path.display()))?;
        std::os::unix::fs::chown(&path, None, Some(gid))
            .map_err(|e| format!("cannot give {} to group {group}: {e}", path.display()))?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o660))
            .map_err(|e| format!("{}: {e}", path.display()))?;
        cvt(unsafe { libc::listen(fd.as_raw_fd(), 16) })
            .map_err(|e| format!("cannot listen on {}: {e}", path.display()))?;
        Ok(Self {
            fd,
            path,
            gid,
            owner_uid: unsafe { libc::geteuid() },
            max,
            connections: Vec::new(),
            refused: 0,
            buf: Vec::with_capacity(4096),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn listen_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }

    /// Accepts every waiting connection; those beyond the limit or of a peer outside the
    /// group get a refusal frame and are closed. Returns how many joined, and the peers
    /// refused.
    pub fn accept(&mut self) -> (u64, Vec<(Peer, String)>) {
        let mut refused = Vec::new();
        let mut accepted = 0;
        loop {
            // SAFETY: accept4 on our listening socket; the new fd is owned at once.
            let raw = unsafe {
                libc::accept4(
                    self.fd.as_raw_fd(),
                    std::ptr::null_mut(),
                    std::ptr::null_mut(),
                    libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC,
                )
            };
            if raw < 0 {
                break;
            }
            let fd = unsafe { OwnedFd::from_raw_fd(raw) };
            let Ok(peer) = peer_of(fd.as_raw_fd()) else {
                continue;
            };
            let why = if !admitted(&peer, self.owner_uid, self.gid) {
                Some(format!(
                    "uid {} is not in the cell's group (commands.group, gid {})",
                    peer.uid, self.gid
                ))
            } else if self.connections.len() >= self.max {
                Some(format!(
                    "the cell serves {} socket clients at once, all taken (commands.max_clients)",
                    self.max
                ))
            } else {
                None
            };
            match why {
                Some(why) => {
                    let mut buf = Vec::new();
                    frame(TAG_REFUSED, why.as_bytes(), &mut buf);
                    let _ = send_frame(fd.as_raw_fd(), &buf);
                    self.refused += 1;
                    refused.push((peer, why));
                }
                None => {
                    accepted += 1;
                    self.connections.push(Connection {
                        fd,
                        peer,
                        client: None,
                        dropped: 0,
                    })
                }
            }
        }
        (accepted, refused)
    }

    /// Reads every waiting command of connection `i` into `commands` (a malformed frame is
    /// skipped); `Err(Closed)` when the connection closed.
    pub fn read(&mut self, i: usize, commands: &mut Vec<CommandSample>) -> Result<(), Closed> {
        let fd = self.connections[i].fd.as_raw_fd();
        let mut buf = [0u8; HEADER + std::mem::size_of::<CommandSample>() + 64];
        loop {
            // SAFETY: reading into a local buffer of its length.
            let n =
                unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), libc::MSG_DONTWAIT) };
            if n == 0 {
                return Err(Closed);
            }
            if n < 0 {
                let e = io::Error::last_os_error();
                return match e.kind() {
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(()),
                    _ => Err(Closed),
                };
            }
            if let Some((TAG_COMMAND, payload)) = parse(&buf[..n as usize])
                && let Some(c) = sample_of::<CommandSample>(payload)
            {
                commands.push(c);
            }
        }
    }

    /// Sends a status sample to every connection (dropped, and counted, where it cannot
    /// take it now).
    pub fn broadcast_status(&mut self, s: &StatusSample) {
        let mut buf = std::mem::take(&mut self.buf);
        frame(TAG_STATUS, bytes_of(s), &mut buf);
        for c in &mut self.connections {
            if send_frame(c.fd.as_raw_fd(), &buf).is_err() {
                c.dropped += 1;
            }
        }
        self.buf = buf;
    }

    /// Sends a reply to the connection of its client, if it is one of ours.
    pub fn reply(&mut self, r: &ReplySample) {
        let mut buf = std::mem::take(&mut self.buf);
        frame(TAG_REPLY, bytes_of(r), &mut buf);
        for c in &mut self.connections {
            if c.client == Some(r.client) && send_frame(c.fd.as_raw_fd(), &buf).is_err() {
                c.dropped += 1;
            }
        }
        self.buf = buf;
    }
}

fn send_frame(fd: RawFd, buf: &[u8]) -> io::Result<()> {
    // SAFETY: sending from a valid buffer; no SIGPIPE for a peer that went away.
    let n = unsafe {
        libc::send(
            fd,
            buf.as_ptr().cast(),
            buf.len(),
            libc::MSG_DONTWAIT | libc::MSG_NOSIGNAL,
        )
    };
    if n < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(())
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}
