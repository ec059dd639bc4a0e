//! `opal-asyncip`: the frame of OPAL-RT's AsyncIP example (`#pragma pack(1)`, little-endian).
//!
//! ```text
//! offset  size  field
//!      0     2  dev_id   i16   sender's device id
//!      2     4  msg_id   i32   sequence number
//!      6     2  msg_len  i16   data bytes = 8·n
//!      8   8·n  data     n × f64, n ≤ 64
//! ```
//!
//! A datagram whose size is not exactly `8 + msg_len` is rejected, as the OPAL side does.
//! Once [`Packet::check_len`] has passed, no accessor panics and every accessor is meaningful;
//! before, accessors still never panic (a field outside the buffer reads as 0).

use super::{bytes, WireError};

/// Header bytes before the values.
pub const HEADER_LEN: usize = 8;
/// Most values in one frame (the AsyncIP example's limit).
pub const MAX_VALUES: usize = 64;
/// Largest valid datagram.
pub const MAX_LEN: usize = HEADER_LEN + 8 * MAX_VALUES;

mod field {
    use core::ops::Range;
    pub const DEV_ID: Range<usize> = 0..2;
    pub const MSG_ID: Range<usize> = 2..6;
    pub const MSG_LEN: Range<usize> = 6..8;
    pub const DATA: usize = 8;
}

/// Zero-copy view of an `opal-asyncip` datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wrap a buffer without checking it. Accessors never panic, but read 0 outside it.
    pub const fn new_unchecked(buffer: T) -> Packet<T> {
        Packet { buffer }
    }

    /// Wrap a buffer and [`check_len`](Self::check_len) it.
    pub fn new_checked(buffer: T) -> Result<Packet<T>, WireError> {
        let p = Packet::new_unchecked(buffer);
        p.check_len()?;
        Ok(p)
    }

    /// Check that the buffer is one complete, valid frame: at least the header, `msg_len` a
    /// non-negative multiple of 8 of at most 64 values, and size exactly `8 + msg_len`.
    /// O(1).
    pub fn check_len(&self) -> Result<(), WireError> {
        let len = self.buffer.as_ref().len();
        if len < HEADER_LEN {
            return Err(WireError::Truncated {
                needed: HEADER_LEN,
                got: len,
            });
        }
        let msg_len = self.msg_len();
        if msg_len < 0 || msg_len % 8 != 0 {
            return Err(WireError::BadMsgLen { msg_len });
        }
        let data = msg_len as usize;
        let n = data / 8;
        if n > MAX_VALUES {
            return Err(WireError::TooManyValues {
                count: n,
                max: MAX_VALUES,
            });
        }
        let expected = HEADER_LEN + data;
        if len != expected {
            return Err(WireError::LengthMismatch { expected, got: len });
        }
        Ok(())
    }

    /// The underlying buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// `dev_id`, little-endian i16 at offset 0.
    #[inline]
    pub fn dev_id(&self) -> i16 {
        i16::from_le_bytes(bytes::get(self.buffer.as_ref(), field::DEV_ID))
    }

    /// `msg_id` (the sequence number), little-endian i32 at offset 2.
    #[inline]
    pub fn msg_id(&self) -> i32 {
        i32::from_le_bytes(bytes::get(self.buffer.as_ref(), field::MSG_ID))
    }

    /// `msg_len` (data bytes), little-endian i16 at offset 6.
    #[inline]
    pub fn msg_len(&self) -> i16 {
        i16::from_le_bytes(bytes::get(self.buffer.as_ref(), field::MSG_LEN))
    }

    /// Number of values the header declares (0 if `msg_len` is negative).
    #[inline]
    pub fn value_count(&self) -> usize {
        usize::try_from(self.msg_len()).unwrap_or(0) / 8
    }

    /// The raw little-endian value bytes (empty if the buffer is shorter than the header).
    #[inline]
    pub fn data(&self) -> &[u8] {
        self.buffer.as_ref().get(field::DATA..).unwrap_or(&[])
    }

    /// Value `i`, little-endian f64, or `None` if outside the buffer. O(1).
    #[inline]
    pub fn value(&self, i: usize) -> Option<f64> {
        let start = i.checked_mul(8)?.checked_add(field::DATA)?;
        let b = self.buffer.as_ref().get(start..start.checked_add(8)?)?;
        Some(f64::from_le_bytes(b.try_into().ok()?))
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    /// Set `dev_id` (little-endian).
    #[inline]
    pub fn set_dev_id(&mut self, v: i16) {
        bytes::set(self.buffer.as_mut(), field::DEV_ID, v.to_le_bytes());
    }

    /// Set `msg_id` (little-endian).
    #[inline]
    pub fn set_msg_id(&mut self, v: i32) {
        bytes::set(self.buffer.as_mut(), field::MSG_ID, v.to_le_bytes());
    }

    /// Set `msg_len` (little-endian).
    #[inline]
    pub fn set_msg_len(&mut self, v: i16) {
        bytes::set(self.buffer.as_mut(), field::MSG_LEN, v.to_le_bytes());
    }

    /// Set value `i` (little-endian); does nothing outside the buffer. O(1).
    #[inline]
    pub fn set_value(&mut self, i: usize, v: f64) {
        let Some(start) = i.checked_mul(8).and_then(|o| o.checked_add(field::DATA)) else {
            return;
        };
        let Some(end) = start.checked_add(8) else {
            return;
        };
        bytes::set(self.buffer.as_mut(), start..end, v.to_le_bytes());
    }
}

/// High-level frame: header fields and the values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Repr<'a> {
    /// Sender's device id.
    pub dev_id: i16,
    /// Sequence number.
    pub msg_id: i32,
    /// The values (at most [`MAX_VALUES`]).
    pub values: &'a [f64],
}

impl<'a> Repr<'a> {
    /// Parse a frame, decoding its values into `out` (capacity; more values than
    /// `out.len()` is `TooManyValues`). The returned `values` borrow `out`.
    ///
    /// O(n) in values, no allocation; one `memcpy` of the value bytes through a bytemuck view
    /// of `out` (always aligned) plus a little-endian fix-up that is a no-op on LE hosts.
    pub fn parse<T: AsRef<[u8]>>(
        packet: &Packet<T>,
        out: &'a mut [f64],
    ) -> Result<Repr<'a>, WireError> {
        packet.check_len()?;
        let n = packet.value_count();
        let capacity = out.len();
        let dst = out.get_mut(..n).ok_or(WireError::TooManyValues {
            count: n,
            max: capacity,
        })?;
        let src = packet.data();
        let dst_bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut *dst);
        // Equal by check_len (len == 8 + 8·n); tested rather than assumed.
        if dst_bytes.len() != src.len() {
            return Err(WireError::LengthMismatch {
                expected: HEADER_LEN + dst_bytes.len(),
                got: HEADER_LEN + src.len(),
            });
        }
        dst_bytes.copy_from_slice(src);
        for v in dst.iter_mut() {
            *v = f64::from_bits(u64::from_le(v.to_bits()));
        }
        Ok(Repr {
            dev_id: packet.dev_id(),
            msg_id: packet.msg_id(),
            values: dst,
        })
    }

    /// Bytes [`emit`](Self::emit) writes (saturating for impossible counts).
    pub const fn buffer_len(&self) -> usize {
        HEADER_LEN.saturating_add(self.values.len().saturating_mul(8))
    }

    /// Write the frame at the start of `out`, returning its length; bytes after it are left
    /// untouched. `TooManyValues` above 64 values, `BufferTooSmall` if `out` is short.
    /// O(n) in values, no allocation.
    pub fn emit(&self, out: &mut [u8]) -> Result<usize, WireError> {
        let n = self.values.len();
        if n > MAX_VALUES {
            return Err(WireError::TooManyValues {
                count: n,
                max: MAX_VALUES,
            });
        }
        let len = self.buffer_len();
        let capacity = out.len();
        let frame = out.get_mut(..len).ok_or(WireError::BufferTooSmall {
            needed: len,
            capacity,
        })?;
        let mut p = Packet::new_unchecked(&mut *frame);
        p.set_dev_id(self.dev_id);
        p.set_msg_id(self.msg_id);
        // n ≤ 64 so 8·n ≤ 512 fits i16.
        p.set_msg_len((8 * n) as i16);
        if let Some(data) = frame.get_mut(field::DATA..) {
            if cfg!(target_endian = "little") && data.len() == 8 * n {
                data.copy_from_slice(bytemuck::cast_slice(self.values));
            } else {
                for (d, v) in data.chunks_exact_mut(8).zip(self.values) {
                    d.copy_from_slice(&v.to_le_bytes());
                }
            }
        }
        Ok(len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// dev_id 1, msg_id 42, values [1.0, -2.5].
    const GOLDEN: [u8; 24] = [
        0x01, 0x00, // dev_id
        0x2a, 0x00, 0x00, 0x00, // msg_id
        0x10, 0x00, // msg_len = 16
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0x3f, // 1.0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04, 0xc0, // -2.5
    ];

    #[test]
    fn golden_parse() {
        let p = Packet::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!((p.dev_id(), p.msg_id(), p.msg_len()), (1, 42, 16));
        assert_eq!(p.value(1), Some(-2.5));
        assert_eq!(p.value(2), None);
        let mut out = [0.0; 64];
        let r = Repr::parse(&p, &mut out).unwrap();
        assert_eq!(r.dev_id, 1);
        assert_eq!(r.msg_id, 42);
        assert_eq!(r.values, &[1.0, -2.5]);
    }

    #[test]
    fn golden_emit_over_sentinel() {
        let mut buf = [0xA5u8; 40];
        let r = Repr {
            dev_id: 1,
            msg_id: 42,
            values: &[1.0, -2.5],
        };
        assert_eq!(r.buffer_len(), 24);
        assert_eq!(r.emit(&mut buf), Ok(24));
        assert_eq!(&buf[..24], &GOLDEN);
        assert!(buf[24..].iter().all(|&b| b == 0xA5), "wrote past the frame");
    }

    #[test]
    fn negative_msg_id_and_dev_id() {
        let mut buf = [0u8; 8];
        let r = Repr {
            dev_id: -2,
            msg_id: -1,
            values: &[],
        };
        assert_eq!(r.emit(&mut buf), Ok(8));
        assert_eq!(buf, [0xfe, 0xff, 0xff, 0xff, 0xff, 0xff, 0, 0]);
    }

    #[test]
    fn rejects() {
        assert_eq!(
            Packet::new_checked(&GOLDEN[..7]).unwrap_err(),
            WireError::Truncated { needed: 8, got: 7 }
        );
        assert_eq!(
            Packet::new_checked(&GOLDEN[..23]).unwrap_err(),
            WireError::LengthMismatch {
                expected: 24,
                got: 23
            }
        );
        let mut long = [0u8; 25];
        long[..24].copy_from_slice(&GOLDEN);
        assert_eq!(
            Packet::new_checked(&long[..]).unwrap_err(),
            WireError::LengthMismatch {
                expected: 24,
                got: 25
            }
        );
        let mut odd = GOLDEN;
        odd[6] = 15;
        assert_eq!(
            Packet::new_checked(&odd[..]).unwrap_err(),
            WireError::BadMsgLen { msg_len: 15 }
        );
        let mut neg = GOLDEN;
        neg[6] = 0xf8;
        neg[7] = 0xff;
        assert_eq!(
            Packet::new_checked(&neg[..]).unwrap_err(),
            WireError::BadMsgLen { msg_len: -8 }
        );
        let mut big = [0u8; 8 + 8 * 65];
        big[6..8].copy_from_slice(&(8 * 65i16).to_le_bytes());
        assert_eq!(
            Packet::new_checked(&big[..]).unwrap_err(),
            WireError::TooManyValues { count: 65, max: 64 }
        );
    }

    #[test]
    fn output_capacity() {
        let p = Packet::new_checked(&GOLDEN[..]).unwrap();
        let mut out = [0.0; 1];
        assert_eq!(
            Repr::parse(&p, &mut out).unwrap_err(),
            WireError::TooManyValues { count: 2, max: 1 }
        );
        let mut small = [0u8; 23];
        let r = Repr {
            dev_id: 1,
            msg_id: 42,
            values: &[1.0, -2.5],
        };
        assert_eq!(
            r.emit(&mut small),
            Err(WireError::BufferTooSmall {
                needed: 24,
                capacity: 23
            })
        );
        let many = [0.0; 65];
        let r = Repr {
            dev_id: 0,
            msg_id: 0,
            values: &many,
        };
        assert_eq!(
            r.emit(&mut [0u8; 1024]),
            Err(WireError::TooManyValues { count: 65, max: 64 })
        );
    }

    #[test]
    fn unchecked_accessors_never_panic() {
        let p = Packet::new_unchecked(&[0x01u8][..]);
        assert_eq!((p.dev_id(), p.msg_id(), p.msg_len()), (0, 0, 0));
        assert_eq!(p.data(), &[] as &[u8]);
        assert_eq!(p.value(usize::MAX), None);
        let mut b = [0u8; 3];
        let mut p = Packet::new_unchecked(&mut b[..]);
        p.set_msg_len(8);
        p.set_value(usize::MAX, 1.0);
        p.set_dev_id(7);
        assert_eq!(b, [7, 0, 0]);
    }
}
