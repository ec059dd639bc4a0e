//! `villas-binary`: VILLASnode's binary message (version 2), all fields big-endian.
//!
//! ```text
//! offset  size  field
//!      0     1  bits 7–4 version (= 2), bits 3–2 type (0 = data), bits 1–0 reserved (= 0)
//!      1     1  source_index  u8
//!      2     2  length        u16  number of values
//!      4     4  sequence      u32
//!      8     4  ts_sec        u32
//!     12     4  ts_nsec       u32
//!     16   4·n  data          n × f32
//! ```
//!
//! Several messages may follow each other in one datagram ([`Messages`]). Wrong version,
//! type or reserved bits are rejected. Once [`Message::check_len`] has passed no accessor
//! panics and every accessor is meaningful; before, accessors still never panic.

use super::{bytes, Header, IntSlots, Timestamp, WireError};

/// Header bytes of one message.
pub const HEADER_LEN: usize = 16;
/// The only version accepted.
pub const VERSION: u8 = 2;
/// Type of a data message, the only type accepted.
pub const TYPE_DATA: u8 = 0;
/// Most values [`Repr::emit`] writes: one message that fits a single UDP/IPv4 datagram
/// (65 507 payload bytes).
pub const MAX_VALUES: usize = (65_507 - HEADER_LEN) / 4;

mod field {
    use core::ops::Range;
    pub const FLAGS: usize = 0;
    pub const SOURCE_INDEX: usize = 1;
    pub const LENGTH: Range<usize> = 2..4;
    pub const SEQUENCE: Range<usize> = 4..8;
    pub const TS_SEC: Range<usize> = 8..12;
    pub const TS_NSEC: Range<usize> = 12..16;
    pub const DATA: usize = 16;
}

/// Zero-copy view of one message at the start of a buffer (trailing bytes belong to the next
/// message and are ignored by the view).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Message<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Message<T> {
    /// Wrap a buffer without checking it. Accessors never panic, but read 0 outside it.
    pub const fn new_unchecked(buffer: T) -> Message<T> {
        Message { buffer }
    }

    /// Wrap a buffer and [`check_len`](Self::check_len) it.
    pub fn new_checked(buffer: T) -> Result<Message<T>, WireError> {
        let m = Message::new_unchecked(buffer);
        m.check_len()?;
        Ok(m)
    }

    /// Check the header (length, version, type, reserved bits) and that the declared values
    /// are present. O(1).
    pub fn check_len(&self) -> Result<(), WireError> {
        let len = self.buffer.as_ref().len();
        if len < HEADER_LEN {
            return Err(WireError::Truncated {
                needed: HEADER_LEN,
                got: len,
            });
        }
        if self.version() != VERSION {
            return Err(WireError::BadVersion {
                version: self.version(),
            });
        }
        if self.msg_type() != TYPE_DATA {
            return Err(WireError::BadType {
                msg_type: self.msg_type(),
            });
        }
        if self.reserved() != 0 {
            return Err(WireError::BadReserved {
                bits: self.reserved(),
            });
        }
        let needed = self.total_len();
        if len < needed {
            return Err(WireError::Truncated { needed, got: len });
        }
        Ok(())
    }

    /// The underlying buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    #[inline]
    fn flags(&self) -> u8 {
        self.buffer.as_ref().get(field::FLAGS).copied().unwrap_or(0)
    }

    /// Version, bits 7–4 of byte 0.
    #[inline]
    pub fn version(&self) -> u8 {
        self.flags() >> 4
    }

    /// Type, bits 3–2 of byte 0.
    #[inline]
    pub fn msg_type(&self) -> u8 {
        (self.flags() >> 2) & 0b11
    }

    /// Reserved bits 1–0 of byte 0.
    #[inline]
    pub fn reserved(&self) -> u8 {
        self.flags() & 0b11
    }

    /// Source index, byte 1.
    #[inline]
    pub fn source_index(&self) -> u8 {
        self.buffer
            .as_ref()
            .get(field::SOURCE_INDEX)
            .copied()
            .unwrap_or(0)
    }

    /// Number of values, big-endian u16 at offset 2.
    #[inline]
    pub fn length(&self) -> u16 {
        u16::from_be_bytes(bytes::get(self.buffer.as_ref(), field::LENGTH))
    }

    /// Sequence number, big-endian u32 at offset 4.
    #[inline]
    pub fn sequence(&self) -> u32 {
        u32::from_be_bytes(bytes::get(self.buffer.as_ref(), field::SEQUENCE))
    }

    /// Timestamp seconds, big-endian u32 at offset 8.
    #[inline]
    pub fn ts_sec(&self) -> u32 {
        u32::from_be_bytes(bytes::get(self.buffer.as_ref(), field::TS_SEC))
    }

    /// Timestamp nanoseconds, big-endian u32 at offset 12.
    #[inline]
    pub fn ts_nsec(&self) -> u32 {
        u32::from_be_bytes(bytes::get(self.buffer.as_ref(), field::TS_NSEC))
    }

    /// Bytes of this message: header plus `4·length` (at most 16 + 4·65535, no overflow).
    #[inline]
    pub fn total_len(&self) -> usize {
        HEADER_LEN + 4 * usize::from(self.length())
    }

    /// Value `i`, big-endian f32, or `None` past the buffer. Does not check `i < length`.
    #[inline]
    pub fn value(&self, i: usize) -> Option<f32> {
        let start = i.checked_mul(4)?.checked_add(field::DATA)?;
        let b = self.buffer.as_ref().get(start..start.checked_add(4)?)?;
        Some(f32::from_be_bytes(b.try_into().ok()?))
    }

    /// The value bytes this message declares (shorter if the buffer is truncated).
    #[inline]
    pub fn data(&self) -> &[u8] {
        let b = self.buffer.as_ref();
        let end = self.total_len().min(b.len());
        b.get(field::DATA..end).unwrap_or(&[])
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Message<T> {
    /// Set version 2, type data, reserved 0.
    #[inline]
    pub fn set_data_flags(&mut self) {
        self.set_flags(VERSION, TYPE_DATA, 0);
    }

    /// Set byte 0 from its three parts (each masked to its width). Tests use it to forge bad
    /// headers.
    #[inline]
    pub fn set_flags(&mut self, version: u8, msg_type: u8, reserved: u8) {
        let b = ((version & 0x0f) << 4) | ((msg_type & 0b11) << 2) | (reserved & 0b11);
        if let Some(d) = self.buffer.as_mut().get_mut(field::FLAGS) {
            *d = b;
        }
    }

    /// Set the source index.
    #[inline]
    pub fn set_source_index(&mut self, v: u8) {
        if let Some(d) = self.buffer.as_mut().get_mut(field::SOURCE_INDEX) {
            *d = v;
        }
    }

    /// Set `length` (big-endian).
    #[inline]
    pub fn set_length(&mut self, v: u16) {
        bytes::set(self.buffer.as_mut(), field::LENGTH, v.to_be_bytes());
    }

    /// Set `sequence` (big-endian).
    #[inline]
    pub fn set_sequence(&mut self, v: u32) {
        bytes::set(self.buffer.as_mut(), field::SEQUENCE, v.to_be_bytes());
    }

    /// Set `ts_sec` (big-endian).
    #[inline]
    pub fn set_ts_sec(&mut self, v: u32) {
        bytes::set(self.buffer.as_mut(), field::TS_SEC, v.to_be_bytes());
    }

    /// Set `ts_nsec` (big-endian).
    #[inline]
    pub fn set_ts_nsec(&mut self, v: u32) {
        bytes::set(self.buffer.as_mut(), field::TS_NSEC, v.to_be_bytes());
    }
}

/// Iterator over the messages of one datagram. Yields each valid message; on the first
/// invalid one yields its error and then ends. O(1) per message, no allocation.
#[derive(Clone, Debug)]
pub struct Messages<'a> {
    rest: &'a [u8],
    failed: bool,
}

impl<'a> Messages<'a> {
    /// Iterate over the messages in `datagram`.
    pub const fn new(datagram: &'a [u8]) -> Messages<'a> {
        Messages {
            rest: datagram,
            failed: false,
        }
    }
}

impl<'a> Iterator for Messages<'a> {
    type Item = Result<Message<&'a [u8]>, WireError>;

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.rest.is_empty() {
            return None;
        }
        let m = Message::new_unchecked(self.rest);
        if let Err(e) = m.check_len() {
            self.failed = true;
            return Some(Err(e));
        }
        let n = m.total_len();
        let (this, rest) = self.rest.split_at_checked(n)?;
        self.rest = rest;
        Some(Ok(Message::new_unchecked(this)))
    }
}

/// High-level message: header fields and the values (f64 on our side).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Repr<'a> {
    /// Sender's source index.
    pub source_index: u8,
    /// Sequence number.
    pub sequence: u32,
    /// Timestamp, seconds.
    pub ts_sec: u32,
    /// Timestamp, nanoseconds.
    pub ts_nsec: u32,
    /// The values.
    pub values: &'a [f64],
}

impl<'a> Repr<'a> {
    /// Parse one message, converting its f32 values into `out` (capacity: more values than
    /// `out.len()` is `TooManyValues`). O(n) in values, no allocation.
    pub fn parse<T: AsRef<[u8]>>(
        msg: &Message<T>,
        out: &'a mut [f64],
    ) -> Result<Repr<'a>, WireError> {
        msg.check_len()?;
        let n = usize::from(msg.length());
        let capacity = out.len();
        let dst = out.get_mut(..n).ok_or(WireError::TooManyValues {
            count: n,
            max: capacity,
        })?;
        decode_values(msg.data(), dst);
        Ok(Repr {
            source_index: msg.source_index(),
            sequence: msg.sequence(),
            ts_sec: msg.ts_sec(),
            ts_nsec: msg.ts_nsec(),
            values: dst,
        })
    }

    /// Bytes [`emit`](Self::emit) writes (saturating for impossible counts).
    pub const fn buffer_len(&self) -> usize {
        HEADER_LEN.saturating_add(self.values.len().saturating_mul(4))
    }

    /// Write the message at the start of `out` (values rounded to f32), returning its length;
    /// bytes after it are untouched. To build a multi-message datagram, emit into
    /// `&mut out[len..]` again. O(n) in values, no allocation.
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
        let mut m = Message::new_unchecked(&mut *frame);
        m.set_data_flags();
        m.set_source_index(self.source_index);
        // n ≤ MAX_VALUES < 65536.
        m.set_length(n as u16);
        m.set_sequence(self.sequence);
        m.set_ts_sec(self.ts_sec);
        m.set_ts_nsec(self.ts_nsec);
        if let Some(data) = frame.get_mut(field::DATA..) {
            // len = 16 + 4·n exactly, so the cast to `[u8; 4]` words is exact.
            let words: &mut [[u8; 4]] = bytemuck::cast_slice_mut(data);
            for (d, v) in words.iter_mut().zip(self.values) {
                *d = (*v as f32).to_be_bytes();
            }
        }
        Ok(len)
    }
}

/// [`Format::decode_with`](super::Format::decode_with) for `villas-binary`: every message of
/// the datagram is validated (the first error refuses the datagram, before any value is
/// written), the **first** is decoded into `out` (its capacity; more values are
/// `TooManyValues`), the values of `ints` read as integers, and [`Header::messages`] counts them
/// all. An empty datagram is `Truncated`. One pass over the headers, O(n) in values, no
/// allocation, no panic.
#[inline]
pub(crate) fn decode_datagram(
    bytes: &[u8],
    out: &mut [f64],
    ints: IntSlots,
) -> Result<Header, WireError> {
    let first = Message::new_checked(bytes)?;
    // `check_len` passed: the first message's bytes are present, so the split is in range.
    let (frame, rest) = bytes
        .split_at_checked(first.total_len())
        .unwrap_or((bytes, &[]));
    let mut messages: u16 = 1;
    for m in Messages::new(rest) {
        m?;
        messages = messages.saturating_add(1);
    }
    // The header's fields at fixed offsets of a fixed-size copy: no bounds checks.
    let head = Message::new_unchecked(bytes::get::<HEADER_LEN>(frame, 0..HEADER_LEN));
    let count = usize::from(head.length());
    let capacity = out.len();
    let dst = out.get_mut(..count).ok_or(WireError::TooManyValues {
        count,
        max: capacity,
    })?;
    let data = frame.get(field::DATA..).unwrap_or(&[]);
    decode_values(data, dst);
    read_int_slots(data, dst, count, ints);
    Ok(Header {
        seq: Some(head.sequence()),
        count,
        source: i16::from(head.source_index()),
        ts: Some(Timestamp {
            sec: head.ts_sec(),
            nsec: head.ts_nsec(),
        }),
        messages,
    })
}

/// Overwrite `dst[i]` for each integer slot `i < count` with the message's value `i` read as a
/// big-endian two's-complement i32 (VILLASnode's `integer` signal type). `data` is the
/// message's value bytes. O(integer slots), no allocation, no panic.
#[inline]
pub(crate) fn read_int_slots(data: &[u8], dst: &mut [f64], count: usize, ints: IntSlots) {
    if ints == IntSlots::NONE {
        return;
    }
    for (i, d) in dst.iter_mut().enumerate().take(count.min(128)) {
        if ints.contains(i) {
            let w = super::bytes::get::<4>(data, 4 * i..4 * i + 4);
            *d = f64::from(i32::from_be_bytes(w));
        }
    }
}

/// Overwrite the value words of the integer slots in `data` (a message's value bytes) with
/// `values[i]` as a big-endian 32-bit integer: rounded toward zero, two's complement, so −1
/// is `ff ff ff ff` and 2³¹ ≤ v < 2³² keeps its 32 bits (a u32 counter). O(integer slots).
pub(crate) fn write_int_slots(data: &mut [u8], values: &[f64], ints: IntSlots) {
    if ints == IntSlots::NONE {
        return;
    }
    for (i, v) in values.iter().enumerate().take(128) {
        if ints.contains(i) {
            let w = (*v as i64 as u32).to_be_bytes();
            super::bytes::set(data, 4 * i..4 * i + 4, w);
        }
    }
}

/// Convert big-endian f32 words (`src`, a trailing partial word ignored) into `dst`, as many
/// as both hold: `dst[i] = f64::from(f32::from_be_bytes(src[4i..4i+4]))`. O(n), no allocation,
/// no panic.
///
/// The conversion is the one plain loop of [`be_words_to_f64`], compiled up to three times and
/// chosen at run time: the default x86-64 target has only SSE2, which has no byte shuffle, so
/// LLVM vectorises the swap with seven shuffles per four values (≈ 4× a `copy_from_slice` of the
/// frame). Where the CPU has them, the same loop runs compiled for x86-64-v3 (AVX2 `vpshufb`,
/// eight values a step) or x86-64-v2 (SSSE3 `pshufb`), through `pulp`'s feature tokens: the CPU
/// is asked once (cached by `std::is_x86_feature_detected!`), the function pointer is not
/// indirect, and hil-bridge itself keeps `forbid(unsafe_code)` — the `#[target_feature]`
/// trampoline is pulp's. The build flags users get are unchanged. Every path gives the same bits
/// (`cvtps2pd` and `cvtss2sd` are exact, and quiet a NaN alike).
#[inline]
pub(crate) fn decode_values(src: &[u8], dst: &mut [f64]) {
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    {
        if let Some(v3) = pulp::x86::V3::try_new() {
            return v3.vectorize(BeWords { src, dst });
        }
        if let Some(v2) = pulp::x86::V2::try_new() {
            return v2.vectorize(BeWords { src, dst });
        }
    }
    be_words_to_f64(src, dst);
}

/// The conversion loop of [`decode_values`], written so that LLVM vectorises it at whatever
/// target features it is compiled for. Always inlined: into each `pulp` trampoline, so that it
/// is compiled with that trampoline's features.
#[inline(always)]
fn be_words_to_f64(src: &[u8], dst: &mut [f64]) {
    for (d, w) in dst.iter_mut().zip(src.chunks_exact(4)) {
        let w: [u8; 4] = w.try_into().unwrap_or([0; 4]);
        *d = f64::from(f32::from_be_bytes(w));
    }
}

/// [`be_words_to_f64`] as a `pulp` operation (run with a CPU feature token's target features).
#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
struct BeWords<'s, 'd> {
    src: &'s [u8],
    dst: &'d mut [f64],
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
impl pulp::NullaryFnOnce for BeWords<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        be_words_to_f64(self.src, self.dst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// source 3, sequence 258, ts 1.5 s, values [1.0, -2.0].
    const GOLDEN: [u8; 24] = [
        0x20, // version 2, type 0, reserved 0
        0x03, // source_index
        0x00, 0x02, // length
        0x00, 0x00, 0x01, 0x02, // sequence
        0x00, 0x00, 0x00, 0x01, // ts_sec
        0x1d, 0xcd, 0x65, 0x00, // ts_nsec = 500_000_000
        0x3f, 0x80, 0x00, 0x00, // 1.0f
        0xc0, 0x00, 0x00, 0x00, // -2.0f
    ];

    #[test]
    fn golden_parse() {
        let m = Message::new_checked(&GOLDEN[..]).unwrap();
        assert_eq!((m.version(), m.msg_type(), m.reserved()), (2, 0, 0));
        assert_eq!(m.source_index(), 3);
        assert_eq!(m.length(), 2);
        assert_eq!(m.sequence(), 258);
        assert_eq!((m.ts_sec(), m.ts_nsec()), (1, 500_000_000));
        let mut out = [0.0; 8];
        let r = Repr::parse(&m, &mut out).unwrap();
        assert_eq!(r.values, &[1.0, -2.0]);
        assert_eq!(r.sequence, 258);
    }

    #[test]
    fn golden_emit_over_sentinel() {
        let mut buf = [0xA5u8; 32];
        let r = Repr {
            source_index: 3,
            sequence: 258,
            ts_sec: 1,
            ts_nsec: 500_000_000,
            values: &[1.0, -2.0],
        };
        assert_eq!(r.emit(&mut buf), Ok(24));
        assert_eq!(&buf[..24], &GOLDEN);
        assert!(buf[24..].iter().all(|&b| b == 0xA5));
    }

    #[test]
    fn two_messages_in_one_datagram() {
        let mut buf = [0u8; 48];
        buf[..24].copy_from_slice(&GOLDEN);
        buf[24..].copy_from_slice(&GOLDEN);
        buf[24 + 7] = 0x03; // second sequence = 259
        let seqs: Vec<u32> = Messages::new(&buf).map(|m| m.unwrap().sequence()).collect();
        assert_eq!(seqs, [258, 259]);
        // A trailing partial message is an error after the valid ones.
        let items: Vec<_> = Messages::new(&buf[..30]).collect();
        assert_eq!(items.len(), 2);
        assert_eq!(items[1], Err(WireError::Truncated { needed: 16, got: 6 }));
    }

    #[test]
    fn rejects() {
        let mut b = GOLDEN;
        b[0] = 0x10;
        assert_eq!(
            Message::new_checked(&b[..]).unwrap_err(),
            WireError::BadVersion { version: 1 }
        );
        b[0] = 0x24;
        assert_eq!(
            Message::new_checked(&b[..]).unwrap_err(),
            WireError::BadType { msg_type: 1 }
        );
        b[0] = 0x21;
        assert_eq!(
            Message::new_checked(&b[..]).unwrap_err(),
            WireError::BadReserved { bits: 1 }
        );
        assert_eq!(
            Message::new_checked(&GOLDEN[..23]).unwrap_err(),
            WireError::Truncated {
                needed: 24,
                got: 23
            }
        );
        assert_eq!(
            Message::new_checked(&GOLDEN[..15]).unwrap_err(),
            WireError::Truncated {
                needed: 16,
                got: 15
            }
        );
        let m = Message::new_checked(&GOLDEN[..]).unwrap();
        let mut out = [0.0; 1];
        assert_eq!(
            Repr::parse(&m, &mut out).unwrap_err(),
            WireError::TooManyValues { count: 2, max: 1 }
        );
    }

    type Convert = Box<dyn Fn(&[u8], &mut [f64])>;

    /// Each conversion path [`decode_values`] may take on this machine, by name.
    fn conversion_paths() -> Vec<(&'static str, Convert)> {
        let mut paths: Vec<(&'static str, Convert)> = vec![
            ("dispatch", Box::new(decode_values)),
            ("baseline", Box::new(be_words_to_f64)),
        ];
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        {
            if let Some(v3) = pulp::x86::V3::try_new() {
                paths.push((
                    "x86-64-v3",
                    Box::new(move |s, d| v3.vectorize(BeWords { src: s, dst: d })),
                ));
            }
            if let Some(v2) = pulp::x86::V2::try_new() {
                paths.push((
                    "x86-64-v2",
                    Box::new(move |s, d| v2.vectorize(BeWords { src: s, dst: d })),
                ));
            }
        }
        paths
    }

    #[test]
    fn every_conversion_path_gives_the_scalar_bits_for_any_count_and_capacity() {
        let specials = [
            0.0f32,
            -0.0,
            1.0,
            -2.5,
            f32::MIN_POSITIVE,
            1e-40, // subnormal
            f32::MAX,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        let paths = conversion_paths();
        #[cfg(target_arch = "x86_64")]
        assert!(paths.len() >= 3, "this x86-64 machine has at least SSSE3");
        for (name, convert) in &paths {
            for n in 0..=70 {
                let vals: Vec<f32> = (0..n)
                    .map(|i| specials[i % specials.len()] * (i as f32 + 1.0))
                    .collect();
                let mut src: Vec<u8> = vals.iter().flat_map(|v| v.to_be_bytes()).collect();
                src.extend_from_slice(&[0xAB, 0xCD]); // a trailing partial word is ignored
                for cap in [n.saturating_sub(3), n, n + 5] {
                    let mut out = vec![f64::NAN; cap];
                    convert(&src, &mut out);
                    for (i, d) in out.iter().enumerate() {
                        match vals.get(i) {
                            Some(v) => assert_eq!(
                                d.to_bits(),
                                f64::from(*v).to_bits(),
                                "{name}: n {n} i {i}"
                            ),
                            None => assert!(
                                d.is_nan(),
                                "{name}: n {n} i {i}: untouched past the values"
                            ),
                        }
                    }
                }
            }
            // NaNs, signalling and quiet, with payloads: the bits of the scalar conversion.
            let nans = [
                0x7fc0_0000u32,
                0xffc0_0001,
                0x7f80_0001,
                0xff80_1234,
                0x7fbf_ffff,
            ];
            let words: Vec<u32> = (0..37).map(|i| nans[i % nans.len()]).collect();
            let src: Vec<u8> = words.iter().flat_map(|w| w.to_be_bytes()).collect();
            let mut out = vec![0.0; words.len()];
            convert(&src, &mut out);
            for (d, w) in out.iter().zip(&words) {
                assert_eq!(
                    d.to_bits(),
                    f64::from(f32::from_bits(*w)).to_bits(),
                    "{name}: {w:#x}"
                );
            }
        }
    }

    #[test]
    fn unchecked_accessors_never_panic() {
        let m = Message::new_unchecked(&[][..]);
        assert_eq!((m.version(), m.length(), m.sequence()), (0, 0, 0));
        assert_eq!(m.value(usize::MAX), None);
        assert_eq!(m.data(), &[] as &[u8]);
    }
}
