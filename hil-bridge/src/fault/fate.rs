//! One datagram's fate: the [`Draws`] it takes from its direction's random stream, and what
//! they and the spec of its direction do to it (cut, lost, corrupted or truncated through the
//! codec, delayed, reordered, duplicated), counted in its direction's [`DirStats`].

use super::spec::DirFaults;
use super::stats::DirStats;
use crate::wire::{Header, WireError};
use resync_rng::SplitMix64;

/// The draws of one datagram, taken all at once so each datagram consumes the same amount of
/// the stream.
#[derive(Clone, Copy, Debug)]
pub(super) struct Draws {
    loss: f64,
    dup: f64,
    reorder: f64,
    corrupt: f64,
    truncate: f64,
    jitter: [u64; 2],
    bits: u64,
    cut_len: u64,
}

impl Draws {
    /// The next datagram's draws from `r`: the same number of values whatever then happens
    /// to the datagram, so datagram *i*'s fate depends only on the seed and *i*.
    pub(super) fn take(r: &mut SplitMix64) -> Draws {
        Draws {
            loss: r.next_unit(),
            dup: r.next_unit(),
            reorder: r.next_unit(),
            corrupt: r.next_unit(),
            truncate: r.next_unit(),
            jitter: [r.next_u64(), r.next_u64()],
            bits: r.next_u64(),
            cut_len: r.next_u64(),
        }
    }
}

/// What happened to one offered datagram before queueing.
pub(super) enum Fate {
    /// Dropped (already counted).
    Dropped,
    /// Travels on, with these copies' delays (the second only if duplicated).
    Go { delays: [Option<u64>; 2] },
}

/// The datagram being judged: its bytes (the first `len` in use) and, once decoded, its
/// values and header. Damage acts on the bytes, and the codec of the wrapped transport
/// (`decode`) decides again what they say.
pub(super) struct Datagram<'a, D: Fn(&[u8], &mut [f64]) -> Result<Header, WireError>> {
    /// The datagram's bytes.
    pub bytes: &'a mut [u8],
    /// Bytes in use.
    pub len: &'a mut usize,
    /// Its values.
    pub values: &'a mut [f64],
    /// Its header.
    pub header: &'a mut Header,
    /// The wrapped transport's decoder.
    pub decode: D,
}

/// Decides a datagram's fate; damages its bytes in place when it is corrupted or truncated
/// and decodes them again (values and header updated). O(values), no allocation.
pub(super) fn judge<D: Fn(&[u8], &mut [f64]) -> Result<Header, WireError>>(
    faults: &DirFaults,
    st: &mut DirStats,
    d: &Draws,
    in_cut: bool,
    dg: Datagram<'_, D>,
) -> Fate {
    let Datagram {
        bytes,
        len,
        values,
        header,
        decode,
    } = dg;
    st.offered += 1;
    if in_cut {
        st.cut += 1;
        return Fate::Dropped;
    }
    if d.loss < faults.loss {
        st.lost += 1;
        return Fate::Dropped;
    }
    let corrupt = d.corrupt < faults.corrupt;
    // Exclusive, so each damaged datagram is counted under one kind.
    let truncate = !corrupt && d.truncate < faults.truncate;
    if corrupt || truncate {
        let n = (*len).min(bytes.len());
        if corrupt && n > 0 {
            st.corrupted += 1;
            let mut x = d.bits;
            for _ in 0..faults.corrupt_bits {
                let bit = (x % (8 * n as u64)) as usize;
                bytes[bit / 8] ^= 1 << (bit % 8);
                x = x.rotate_left(17).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (x >> 7);
            }
        }
        *len = n;
        if truncate {
            st.truncated += 1;
            *len = if n == 0 {
                0
            } else {
                (d.cut_len % n as u64) as usize
            };
        }
        match decode(&bytes[..*len], values) {
            Ok(h) => {
                *header = h;
                if truncate {
                    st.truncate_accepted += 1;
                } else {
                    st.corrupt_accepted += 1;
                }
            }
            Err(_) => {
                if truncate {
                    st.truncate_refused += 1;
                } else {
                    st.corrupt_refused += 1;
                }
                return Fate::Dropped;
            }
        }
    }
    let delay = |j: u64| {
        let jit = if faults.jitter_us == 0 {
            0
        } else {
            j % (faults.jitter_us * 1000 + 1)
        };
        faults.delay_us * 1000 + jit
    };
    let mut first = delay(d.jitter[0]);
    if d.reorder < faults.reorder {
        st.reordered += 1;
        first += faults.reorder_us * 1000;
    }
    let second = (d.dup < faults.dup).then(|| {
        st.duplicated += 1;
        delay(d.jitter[1])
    });
    for dl in [Some(first), second].into_iter().flatten() {
        if dl > 0 {
            st.delayed += 1;
            st.max_delay_ns = st.max_delay_ns.max(dl);
        }
    }
    Fate::Go {
        delays: [Some(first), second],
    }
}
