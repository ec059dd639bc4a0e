//! `raw`: headerless values, as OPAL-RT's TCP-UDP driver is set up per signal: every value has
//! the same [`Width`] and [`ByteOrder`], and the count is fixed by the signal map (there is no
//! header to say it). A datagram of any other size is rejected.

use super::{ByteOrder, Width, WireError};

/// Largest UDP/IPv4 payload; bounds the value count.
pub const MAX_DATAGRAM: usize = 65_507;

/// Zero-copy view of a raw datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Values<T: AsRef<[u8]>> {
    buffer: T,
    width: Width,
    order: ByteOrder,
}

impl<T: AsRef<[u8]>> Values<T> {
    /// Wrap a buffer without checking it.
    pub const fn new_unchecked(buffer: T, width: Width, order: ByteOrder) -> Values<T> {
        Values {
            buffer,
            width,
            order,
        }
    }

    /// Wrap a buffer that must hold exactly `count` values.
    pub fn new_checked(
        buffer: T,
        width: Width,
        order: ByteOrder,
        count: usize,
    ) -> Result<Values<T>, WireError> {
        let v = Values::new_unchecked(buffer, width, order);
        v.check_len(count)?;
        Ok(v)
    }

    /// Check that the buffer holds exactly `count` values. O(1).
    pub fn check_len(&self, count: usize) -> Result<(), WireError> {
        let max = MAX_DATAGRAM / self.width.bytes();
        if count > max {
            return Err(WireError::TooManyValues { count, max });
        }
        let expected = count * self.width.bytes();
        let got = self.buffer.as_ref().len();
        if got != expected {
            return Err(WireError::LengthMismatch { expected, got });
        }
        Ok(())
    }

    /// Whole values in the buffer.
    pub fn len(&self) -> usize {
        self.buffer.as_ref().len() / self.width.bytes()
    }

    /// True if the buffer holds no whole value.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value `i` in the configured width and order, widened to f64; `None` past the buffer.
    #[inline]
    pub fn get(&self, i: usize) -> Option<f64> {
        let w = self.width.bytes();
        let start = i.checked_mul(w)?;
        let b = self.buffer.as_ref().get(start..start.checked_add(w)?)?;
        Some(read(self.width, self.order, b))
    }
}

#[inline]
fn read(width: Width, order: ByteOrder, b: &[u8]) -> f64 {
    match width {
        Width::F32 => {
            let a: [u8; 4] = b.try_into().unwrap_or([0; 4]);
            f64::from(match order {
                ByteOrder::Little => f32::from_le_bytes(a),
                ByteOrder::Big => f32::from_be_bytes(a),
            })
        }
        Width::F64 => {
            let a: [u8; 8] = b.try_into().unwrap_or([0; 8]);
            match order {
                ByteOrder::Little => f64::from_le_bytes(a),
                ByteOrder::Big => f64::from_be_bytes(a),
            }
        }
    }
}

/// Decode exactly `out.len()` values (the signal map's count). `LengthMismatch` if the
/// datagram is any other size. O(n) in values, no allocation.
pub fn decode(
    width: Width,
    order: ByteOrder,
    bytes: &[u8],
    out: &mut [f64],
) -> Result<usize, WireError> {
    let v = Values::new_checked(bytes, width, order, out.len())?;
    for (d, s) in out.iter_mut().zip(v.buffer.chunks_exact(width.bytes())) {
        *d = read(width, order, s);
    }
    Ok(out.len())
}

/// Encode `values` at the start of `out`, returning the bytes written (f32 width rounds).
/// Bytes after them are untouched. O(n) in values, no allocation.
pub fn encode(
    width: Width,
    order: ByteOrder,
    values: &[f64],
    out: &mut [u8],
) -> Result<usize, WireError> {
    let w = width.bytes();
    let max = MAX_DATAGRAM / w;
    if values.len() > max {
        return Err(WireError::TooManyValues {
            count: values.len(),
            max,
        });
    }
    let len = values.len() * w;
    let capacity = out.len();
    let dst = out.get_mut(..len).ok_or(WireError::BufferTooSmall {
        needed: len,
        capacity,
    })?;
    for (d, v) in dst.chunks_exact_mut(w).zip(values) {
        match (width, order) {
            (Width::F32, ByteOrder::Little) => d.copy_from_slice(&(*v as f32).to_le_bytes()),
            (Width::F32, ByteOrder::Big) => d.copy_from_slice(&(*v as f32).to_be_bytes()),
            (Width::F64, ByteOrder::Little) => d.copy_from_slice(&v.to_le_bytes()),
            (Width::F64, ByteOrder::Big) => d.copy_from_slice(&v.to_be_bytes()),
        }
    }
    Ok(len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_all_widths_and_orders() {
        let cases: [(Width, ByteOrder, &[u8]); 4] = [
            (
                Width::F32,
                ByteOrder::Little,
                &[0, 0, 0x80, 0x3f, 0, 0, 0, 0xc0],
            ),
            (
                Width::F32,
                ByteOrder::Big,
                &[0x3f, 0x80, 0, 0, 0xc0, 0, 0, 0],
            ),
            (
                Width::F64,
                ByteOrder::Little,
                &[0, 0, 0, 0, 0, 0, 0xf0, 0x3f, 0, 0, 0, 0, 0, 0, 0, 0xc0],
            ),
            (
                Width::F64,
                ByteOrder::Big,
                &[0x3f, 0xf0, 0, 0, 0, 0, 0, 0, 0xc0, 0, 0, 0, 0, 0, 0, 0],
            ),
        ];
        for (w, o, golden) in cases {
            let mut buf = [0xA5u8; 24];
            assert_eq!(encode(w, o, &[1.0, -2.0], &mut buf), Ok(golden.len()));
            assert_eq!(&buf[..golden.len()], golden, "{w:?} {o:?}");
            assert!(buf[golden.len()..].iter().all(|&b| b == 0xA5));
            let mut out = [0.0; 2];
            assert_eq!(decode(w, o, golden, &mut out), Ok(2));
            assert_eq!(out, [1.0, -2.0]);
            let v = Values::new_unchecked(golden, w, o);
            assert_eq!((v.len(), v.get(1), v.get(2)), (2, Some(-2.0), None));
        }
    }

    #[test]
    fn count_is_fixed_by_the_map() {
        let mut out = [0.0; 3];
        assert_eq!(
            decode(Width::F64, ByteOrder::Little, &[0; 16], &mut out),
            Err(WireError::LengthMismatch {
                expected: 24,
                got: 16
            })
        );
        assert_eq!(
            encode(Width::F32, ByteOrder::Big, &[1.0; 3], &mut [0u8; 11]),
            Err(WireError::BufferTooSmall {
                needed: 12,
                capacity: 11
            })
        );
    }
}
