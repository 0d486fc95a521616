//! The client's end of the cell's Unix socket (nerve-broker's `socket` module has the other).

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::Path;

use nerve_ipc::frames::{
    TAG_COMMAND, TAG_REFUSED, TAG_REPLY, TAG_STATUS, bytes_of, frame, parse, sample_of,
};
use nerve_ipc::{CommandSample, ReplySample, StatusSample};

use crate::Error;

pub struct Connection {
    fd: OwnedFd,
    buf: Vec<u8>,
}

impl Connection {
    pub fn open(path: &Path) -> Result<Self, Error> {
        let c_path = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| Error::Transport(format!("{} holds a NUL byte", path.display())))?;
        // SAFETY: zeroed is a valid sockaddr_un.
        let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
        addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
        let bytes = c_path.as_bytes_with_nul();
        if bytes.len() > addr.sun_path.len() {
            return Err(Error::Transport(format!(
                "{}: too long for a Unix socket",
                path.display()
            )));
        }
        for (d, s) in addr.sun_path.iter_mut().zip(bytes) {
            *d = *s as libc::c_char;
        }
        // SAFETY: plain socket calls; the fd is owned at once.
        let fd = unsafe {
            let raw = libc::socket(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0);
            if raw < 0 {
                return Err(Error::Transport(format!(
                    "socket: {}",
                    io::Error::last_os_error()
                )));
            }
            OwnedFd::from_raw_fd(raw)
        };
        // SAFETY: a valid address of its size.
        let rc = unsafe {
            libc::connect(
                fd.as_raw_fd(),
                (&addr as *const libc::sockaddr_un).cast(),
                std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t,
            )
        };
        if rc != 0 {
            let e = io::Error::last_os_error();
            return Err(match e.kind() {
                io::ErrorKind::NotFound | io::ErrorKind::ConnectionRefused => Error::NoCell {
                    namespace: path.display().to_string(),
                },
                io::ErrorKind::PermissionDenied => Error::NoRoom(format!(
                    "{}: permission denied (the socket admits the cell's commands.group only)",
                    path.display()
                )),
                _ => Error::Transport(format!("cannot connect to {}: {e}", path.display())),
            });
        }
        let mut c = Self {
            fd,
            buf: Vec::with_capacity(4096),
        };
        // A refusal (outside the group, no room) comes at once; wait briefly for it.
        let mut pfd = libc::pollfd {
            fd: c.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut pfd, 1, 50) };
        c.receive()?;
        Ok(c)
    }

    pub fn send(&mut self, c: &CommandSample) -> Result<(), Error> {
        frame(TAG_COMMAND, bytes_of(c), &mut self.buf);
        // SAFETY: sending from a valid buffer; no SIGPIPE.
        let n = unsafe {
            libc::send(
                self.fd.as_raw_fd(),
                self.buf.as_ptr().cast(),
                self.buf.len(),
                libc::MSG_NOSIGNAL,
            )
        };
        if n < 0 {
            return Err(Error::Transport(format!(
                "cannot send to the cell: {}",
                io::Error::last_os_error()
            )));
        }
        Ok(())
    }

    /// Everything waiting: the newest status and the replies.
    pub fn receive(&mut self) -> Result<(Option<StatusSample>, Vec<ReplySample>), Error> {
        let mut status = None;
        let mut replies = Vec::new();
        let mut buf = [0u8; 2048];
        loop {
            // SAFETY: reading into a local buffer of its length.
            let n = unsafe {
                libc::recv(
                    self.fd.as_raw_fd(),
                    buf.as_mut_ptr().cast(),
                    buf.len(),
                    libc::MSG_DONTWAIT,
                )
            };
            if n == 0 {
                return Err(Error::Transport("the cell closed the connection".into()));
            }
            if n < 0 {
                let e = io::Error::last_os_error();
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) {
                    return Ok((status, replies));
                }
                return Err(Error::Transport(format!("cannot read from the cell: {e}")));
            }
            match parse(&buf[..n as usize]) {
                Some((TAG_STATUS, p)) => status = sample_of::<StatusSample>(p).or(status),
                Some((TAG_REPLY, p)) => replies.extend(sample_of::<ReplySample>(p)),
                Some((TAG_REFUSED, p)) => {
                    return Err(Error::NoRoom(String::from_utf8_lossy(p).into_owned()));
                }
                _ => {}
            }
        }
    }
}
