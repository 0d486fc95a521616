//! The wire samples over a byte stream of messages (the cell's Unix socket, for users other
//! than the cell's own): each message is a frame of an 8-byte header, the tag and the
//! payload's length (both u32 little-endian), then the sample's bytes as they are in memory
//! (`#[repr(C)]`, the same layout the iceoryx2 services carry).

/// Frame tags.
pub const TAG_STATUS: u32 = 1;
pub const TAG_REPLY: u32 = 2;
pub const TAG_COMMAND: u32 = 3;
/// The broker refuses the connection; the payload is the reason, UTF-8.
pub const TAG_REFUSED: u32 = 4;
/// Bytes of a frame's header.
pub const HEADER: usize = 8;

/// A frame of `tag` around `payload`, into `out` (cleared first).
pub fn frame(tag: u32, payload: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&tag.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
}

/// A frame's tag and payload, if it has a whole header and the length it announces.
pub fn parse(message: &[u8]) -> Option<(u32, &[u8])> {
    if message.len() < HEADER {
        return None;
    }
    let tag = u32::from_le_bytes(message[0..4].try_into().ok()?);
    let len = u32::from_le_bytes(message[4..8].try_into().ok()?) as usize;
    (message.len() == HEADER + len).then(|| (tag, &message[HEADER..]))
}

/// A wire sample: plain old data, every bit pattern a value.
///
/// # Safety
/// Implemented only for the `#[repr(C)]` samples of this crate, made of integers, floats
/// and byte arrays with no padding.
pub unsafe trait Plain: Copy + Default {}

unsafe impl Plain for crate::CommandSample {}
unsafe impl Plain for crate::ReplySample {}
unsafe impl Plain for crate::StatusSample {}

/// The bytes of a sample.
pub fn bytes_of<T: Plain>(v: &T) -> &[u8] {
    // SAFETY: `Plain` samples are readable as bytes (no padding, no pointers).
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// A sample from a frame's payload, if it has the sample's exact size.
pub fn sample_of<T: Plain>(payload: &[u8]) -> Option<T> {
    if payload.len() != std::mem::size_of::<T>() {
        return None;
    }
    let mut v = T::default();
    // SAFETY: a `Plain` sample of exactly this many bytes; every bit pattern is a value.
    unsafe {
        std::ptr::copy_nonoverlapping(
            payload.as_ptr(),
            (&mut v as *mut T).cast::<u8>(),
            payload.len(),
        )
    };
    Some(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CommandSample, ReplySample, StatusSample};

    #[test]
    fn a_sample_goes_through_a_frame_unchanged() {
        let mut c = CommandSample {
            client: 7,
            id: 42,
            kind: 4,
            count: 2,
            ..Default::default()
        };
        c.values[1] = -1.5;
        let mut buf = Vec::new();
        frame(TAG_COMMAND, bytes_of(&c), &mut buf);
        let (tag, payload) = parse(&buf).unwrap();
        assert_eq!(tag, TAG_COMMAND);
        assert_eq!(sample_of::<CommandSample>(payload), Some(c));
        // The wrong size is no sample; a short frame is no frame.
        assert_eq!(sample_of::<ReplySample>(payload), None);
        assert_eq!(parse(&buf[..buf.len() - 1]), None);
    }

    #[test]
    fn the_samples_have_no_padding() {
        // Each size is the sum of its fields' (what `Plain` promises).
        assert_eq!(
            std::mem::size_of::<CommandSample>(),
            5 * 8 + 4 * 4 + 2 * 8 + 2 * 4 + 32 + 16 * 8 * 8 + 2 * 8 * 8
        );
        assert_eq!(
            std::mem::size_of::<ReplySample>(),
            4 * 8 + 4 * 4 + 2 * 8 + 2 * 8 + 32
        );
        assert_eq!(
            std::mem::size_of::<StatusSample>(),
            6 * 8 + 8 * 4 + 2 * 8 + 7 * 8 + 7 * 8 * 8 + 32
        );
    }
}
