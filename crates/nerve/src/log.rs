//! One line, one write: how every nerve process prints to stderr.
//!
//! `eprintln!` may issue several writes for one line, so the lines of processes sharing a
//! terminal or a pipe interleave mid-line. [`line`] formats the whole text first, prefixes
//! every line of it with `nerve <role>: `, and writes it with one `write_all`, so each line
//! arrives whole: at `nerve run`, which forwards its children's lines, and in systemd's
//! journal when a process runs alone. Never on a real-time path: it allocates.

use std::fmt::Write as _;
use std::io::Write as _;

/// Writes `text`, every line prefixed with `nerve <role>: `, in one write to stderr.
pub fn line(role: &str, text: std::fmt::Arguments<'_>) {
    let mut body = String::new();
    let _ = body.write_fmt(text);
    let mut out = String::with_capacity(body.len() + 32);
    for l in body.lines() {
        let _ = writeln!(out, "nerve {role}: {l}");
    }
    let _ = std::io::stderr().lock().write_all(out.as_bytes());
}

/// `say!("plant", "{} cycles", n)`: a [`line`] of `format!`-style arguments.
macro_rules! say {
    ($role:expr, $($arg:tt)*) => {
        $crate::log::line($role, format_args!($($arg)*))
    };
}
pub(crate) use say;
