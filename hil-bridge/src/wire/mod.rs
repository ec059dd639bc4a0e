//! Wire formats between the controller and the plant.
//!
//! Each format has a zero-copy view over a byte slice (`Packet` / `Message` / [`raw::Values`])
//! whose offsets live in a private `field` module and whose every access names its byte order,
//! plus a high-level `Repr` with `parse`, `emit` and `buffer_len`, in the style of smoltcp.
//!
//! Guarantees, for every function in this module tree:
//! - **no allocation**;
//! - **no panic on any input**: buffers are read with `get()` and checked arithmetic; an
//!   unchecked accessor on a buffer too short for its field returns 0 instead of panicking
//!   (call `check_len`/`new_checked` first to get meaningful values);
//! - cost is O(n) in the number of values (O(1) for header fields).
//!
//! Values are `f64` on our side; `villas-binary` carries `f32` and is converted.
//!
//! [`Format`] is the format-agnostic entry point used by [`crate::link`].

use core::fmt;
use core::str::FromStr;

use serde::{Deserialize, Serialize};

pub mod opal_asyncip;
pub mod raw;
pub mod villas;

/// Byte order of a multi-byte field or value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ByteOrder {
    /// Least significant byte first (x86, OPAL-RT targets, AsyncIP example).
    #[default]
    Little,
    /// Most significant byte first (network order, VILLASnode).
    Big,
}

/// Width of one value on the wire for the `raw` format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Width {
    /// IEEE-754 single precision, 4 bytes.
    F32,
    /// IEEE-754 double precision, 8 bytes.
    #[default]
    F64,
}

impl Width {
    /// Bytes per value.
    pub const fn bytes(self) -> usize {
        match self {
            Width::F32 => 4,
            Width::F64 => 8,
        }
    }
}

/// Timestamp carried by a frame (`villas-binary` only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Default)]
pub struct Timestamp {
    /// Seconds.
    pub sec: u32,
    /// Nanoseconds within the second (not range-checked: it is the sender's business).
    pub nsec: u32,
}

/// The slots a `villas-binary` message carries as 32-bit two's-complement integers instead of
/// f32 (VILLASnode's `integer` signal type: each value of a message is "32 bit floating-point
/// or integer", the type fixed per signal by the node's configuration). A counter in such a
/// slot is exact to 2³¹ − 1 (and wraps as a u32 past it), where an f32 is exact only to 2²⁴.
/// One bit per slot: a map has at most 4 + 8·[`MAX_DG`](crate::signals::MAX_DG) = 84 distinct
/// names, so 128 bits cover every valid map. Other formats ignore it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
pub struct IntSlots(pub u128);

impl IntSlots {
    /// No integer slot (every value an f32).
    pub const NONE: IntSlots = IntSlots(0);

    /// These slots and `slot` (a slot ≥ 128 is ignored). O(1).
    #[must_use]
    pub const fn with(self, slot: usize) -> IntSlots {
        if slot < 128 {
            IntSlots(self.0 | (1u128 << slot))
        } else {
            self
        }
    }

    /// True if `slot` is an integer slot. O(1).
    #[inline]
    pub const fn contains(self, slot: usize) -> bool {
        slot < 128 && self.0 & (1u128 << slot) != 0
    }
}

/// What a sender writes besides the values: the header fields and, for `villas-binary`, the
/// integer slots.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Emit {
    /// Sequence number (`msg_id` as the same 32 bits, or the villas `sequence`).
    pub seq: u32,
    /// `dev_id`, or the villas `source_index` (0..=255, else `FieldRange`).
    pub source: i16,
    /// The villas sender timestamp (CLOCK_REALTIME as the caller read it; 0 = none).
    pub ts: Timestamp,
    /// villas-binary: the slots carried as integers.
    pub ints: IntSlots,
}

/// What [`Format::decode`] learned from a datagram's header.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Header {
    /// Sequence number (`msg_id` reinterpreted as `u32`, or villas `sequence`); `None` for
    /// `raw`, which has no header: take it from the signal map's `seq` slot.
    pub seq: Option<u32>,
    /// Number of values written to the output slice.
    pub count: usize,
    /// `dev_id` (opal-asyncip) or `source_index` (villas-binary); 0 for raw.
    pub source: i16,
    /// Sender timestamp, if the format carries one.
    pub ts: Option<Timestamp>,
    /// Messages in the datagram (1, except for a villas-binary datagram holding several: the
    /// first is the frame, the others are validated and counted, see [`Format::decode`]).
    pub messages: u16,
}

/// Why a datagram was refused, with the numbers involved. Small and `Copy`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case", tag = "reason")]
pub enum WireError {
    /// Fewer bytes than the header (or the declared values) need.
    Truncated {
        /// Bytes required.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The datagram size differs from what its header (or the signal map) declares.
    LengthMismatch {
        /// Size declared.
        expected: usize,
        /// Size received.
        got: usize,
    },
    /// `opal-asyncip` `msg_len` negative or not a multiple of 8.
    BadMsgLen {
        /// The field as received.
        msg_len: i16,
    },
    /// More values than the format (or the output slice) can hold.
    TooManyValues {
        /// Values declared or offered.
        count: usize,
        /// Maximum accepted.
        max: usize,
    },
    /// The output buffer given to an encoder is too small.
    BufferTooSmall {
        /// Bytes required.
        needed: usize,
        /// Bytes available.
        capacity: usize,
    },
    /// villas-binary version field is not 2.
    BadVersion {
        /// Version received.
        version: u8,
    },
    /// villas-binary type is not 0 (data).
    BadType {
        /// Type received.
        msg_type: u8,
    },
    /// villas-binary reserved bits are not 0.
    BadReserved {
        /// The two reserved bits received.
        bits: u8,
    },
    /// A value does not fit the header field it must go into (e.g. a `dev_id` that is not a
    /// valid villas `source_index`).
    FieldRange {
        /// The value offered.
        value: i64,
        /// Largest value accepted.
        max: i64,
    },
}

/// The kind of a [`WireError`], without its numbers: an index for per-reason counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorKind {
    /// [`WireError::Truncated`].
    Truncated,
    /// [`WireError::LengthMismatch`].
    LengthMismatch,
    /// [`WireError::BadMsgLen`].
    BadMsgLen,
    /// [`WireError::TooManyValues`].
    TooManyValues,
    /// [`WireError::BufferTooSmall`].
    BufferTooSmall,
    /// [`WireError::BadVersion`].
    BadVersion,
    /// [`WireError::BadType`].
    BadType,
    /// [`WireError::BadReserved`].
    BadReserved,
    /// [`WireError::FieldRange`].
    FieldRange,
}

impl ErrorKind {
    /// Every kind, in declaration order (`kind as usize` indexes this array).
    pub const ALL: [ErrorKind; 9] = [
        ErrorKind::Truncated,
        ErrorKind::LengthMismatch,
        ErrorKind::BadMsgLen,
        ErrorKind::TooManyValues,
        ErrorKind::BufferTooSmall,
        ErrorKind::BadVersion,
        ErrorKind::BadType,
        ErrorKind::BadReserved,
        ErrorKind::FieldRange,
    ];

    /// Short kebab-case name, as used in JSON and on stderr.
    pub const fn name(self) -> &'static str {
        match self {
            ErrorKind::Truncated => "truncated",
            ErrorKind::LengthMismatch => "length-mismatch",
            ErrorKind::BadMsgLen => "bad-msg-len",
            ErrorKind::TooManyValues => "too-many-values",
            ErrorKind::BufferTooSmall => "buffer-too-small",
            ErrorKind::BadVersion => "bad-version",
            ErrorKind::BadType => "bad-type",
            ErrorKind::BadReserved => "bad-reserved",
            ErrorKind::FieldRange => "field-range",
        }
    }
}

impl WireError {
    /// The kind, for per-reason counters.
    pub const fn kind(&self) -> ErrorKind {
        match self {
            WireError::Truncated { .. } => ErrorKind::Truncated,
            WireError::LengthMismatch { .. } => ErrorKind::LengthMismatch,
            WireError::BadMsgLen { .. } => ErrorKind::BadMsgLen,
            WireError::TooManyValues { .. } => ErrorKind::TooManyValues,
            WireError::BufferTooSmall { .. } => ErrorKind::BufferTooSmall,
            WireError::BadVersion { .. } => ErrorKind::BadVersion,
            WireError::BadType { .. } => ErrorKind::BadType,
            WireError::BadReserved { .. } => ErrorKind::BadReserved,
            WireError::FieldRange { .. } => ErrorKind::FieldRange,
        }
    }
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            WireError::Truncated { needed, got } => {
                write!(f, "truncated: {got} bytes, at least {needed} needed")
            }
            WireError::LengthMismatch { expected, got } => {
                write!(
                    f,
                    "length mismatch: {got} bytes, header declares {expected}"
                )
            }
            WireError::BadMsgLen { msg_len } => {
                write!(
                    f,
                    "bad msg_len {msg_len}: must be a non-negative multiple of 8"
                )
            }
            WireError::TooManyValues { count, max } => {
                write!(f, "too many values: {count}, at most {max}")
            }
            WireError::BufferTooSmall { needed, capacity } => {
                write!(
                    f,
                    "output buffer too small: {needed} bytes needed, {capacity} available"
                )
            }
            WireError::BadVersion { version } => write!(f, "bad version {version}, expected 2"),
            WireError::BadType { msg_type } => write!(f, "bad type {msg_type}, expected 0 (data)"),
            WireError::BadReserved { bits } => {
                write!(f, "reserved bits are {bits:#04b}, expected 0")
            }
            WireError::FieldRange { value, max } => {
                write!(f, "value {value} does not fit its header field (max {max})")
            }
        }
    }
}

impl std::error::Error for WireError {}

/// A datagram format, as named in configuration (`format = "opal-asyncip"`).
///
/// Serde names: `"opal-asyncip"`, `"villas-binary"`, `{ raw = { width = "f32", order = "big" } }`.
/// [`FromStr`]/[`Display`](fmt::Display) use the command-line spelling: `opal-asyncip`,
/// `villas-binary`, `raw` (= `raw-f64-le`), `raw-f32-be`, …
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// OPAL-RT AsyncIP example layout, little-endian f64 (the default).
    #[default]
    #[serde(rename = "opal-asyncip")]
    OpalAsyncIp,
    /// VILLASnode binary messages, big-endian f32.
    VillasBinary,
    /// Headerless values; the count is fixed by the signal map.
    Raw {
        /// Bytes per value.
        #[serde(default)]
        width: Width,
        /// Byte order of each value.
        #[serde(default)]
        order: ByteOrder,
    },
}

impl Format {
    /// Most values one datagram of this format may carry.
    pub const fn max_values(&self) -> usize {
        match self {
            Format::OpalAsyncIp => opal_asyncip::MAX_VALUES,
            Format::VillasBinary => villas::MAX_VALUES,
            Format::Raw { width, .. } => raw::MAX_DATAGRAM / width.bytes(),
        }
    }

    /// Bytes of a datagram carrying `n` values (one message for villas), or `None` if `n` is
    /// more than the format allows.
    pub const fn buffer_len(&self, n: usize) -> Option<usize> {
        if n > self.max_values() {
            return None;
        }
        Some(match self {
            Format::OpalAsyncIp => opal_asyncip::HEADER_LEN + 8 * n,
            Format::VillasBinary => villas::HEADER_LEN + 4 * n,
            Format::Raw { width, .. } => width.bytes() * n,
        })
    }

    /// Decode one datagram into `out_values`, returning what the header said.
    ///
    /// - `opal-asyncip`: `out_values.len()` is the capacity; more values are `TooManyValues`.
    /// - `villas-binary`: every message of the datagram is validated, the **first** one is
    ///   decoded — as VILLASnode's own reader takes a datagram — and [`Header::messages`] says
    ///   how many there were (the link counts the others, `villas_extra_messages`).
    /// - `raw`: `out_values.len()` is the expected count fixed by the signal map; any other
    ///   datagram size is `LengthMismatch`.
    ///
    /// Every value is read as an f32 (villas-binary); see [`decode_with`](Self::decode_with)
    /// for integer slots. O(n) in values, no allocation, no panic.
    #[inline]
    pub fn decode(&self, bytes: &[u8], out_values: &mut [f64]) -> Result<Header, WireError> {
        self.decode_with(bytes, out_values, IntSlots::NONE)
    }

    /// [`decode`](Self::decode), with the `villas-binary` values of `ints` read as 32-bit
    /// integers (exact, see [`IntSlots`]). O(n) in values, no allocation, no panic.
    ///
    /// Inlined so that the [`Header`] is built in the caller's frame: returned through memory
    /// field by field, a caller that then copies it whole waits on store forwarding (a third
    /// of the opal-asyncip decode in the wire bench).
    #[inline]
    pub fn decode_with(
        &self,
        bytes: &[u8],
        out_values: &mut [f64],
        ints: IntSlots,
    ) -> Result<Header, WireError> {
        match *self {
            Format::OpalAsyncIp => {
                // `parse` runs `check_len`.
                let packet = opal_asyncip::Packet::new_unchecked(bytes);
                let repr = opal_asyncip::Repr::parse(&packet, out_values)?;
                Ok(Header {
                    seq: Some(repr.msg_id as u32),
                    count: repr.values.len(),
                    source: repr.dev_id,
                    ts: None,
                    messages: 1,
                })
            }
            Format::VillasBinary => villas::decode_datagram(bytes, out_values, ints),
            Format::Raw { width, order } => {
                let n = raw::decode(width, order, bytes, out_values)?;
                Ok(Header {
                    seq: None,
                    count: n,
                    source: 0,
                    ts: None,
                    messages: 1,
                })
            }
        }
    }

    /// Encode one datagram into `out`, returning its length in bytes.
    ///
    /// `seq` goes into `msg_id` (as the same 32 bits) or the villas `sequence`; `dev_id` into
    /// `dev_id` or the villas `source_index` (0..=255, else `FieldRange`). `raw` writes the
    /// values only (`seq` and `dev_id` unused: the signal map carries `seq` in a slot).
    /// villas timestamps are written as 0 and every value as an f32; see
    /// [`encode_with`](Self::encode_with).
    ///
    /// O(n) in values, no allocation, no panic; on error `out` may be partly written.
    pub fn encode(
        &self,
        seq: u32,
        dev_id: i16,
        values: &[f64],
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        let e = Emit {
            seq,
            source: dev_id,
            ..Emit::default()
        };
        self.encode_with(&e, values, out)
    }

    /// [`encode`](Self::encode) with every header field given: the villas timestamp, and the
    /// villas slots of `e.ints` written as 32-bit integers (the value rounded toward zero,
    /// as the same 32 bits for 2³¹ ≤ v < 2³²). O(n) in values, no allocation, no panic.
    pub fn encode_with(
        &self,
        e: &Emit,
        values: &[f64],
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        match *self {
            Format::OpalAsyncIp => {
                let repr = opal_asyncip::Repr {
                    dev_id: e.source,
                    msg_id: e.seq as i32,
                    values,
                };
                repr.emit(out)
            }
            Format::VillasBinary => {
                let source_index = u8::try_from(e.source).map_err(|_| WireError::FieldRange {
                    value: i64::from(e.source),
                    max: i64::from(u8::MAX),
                })?;
                let repr = villas::Repr {
                    source_index,
                    sequence: e.seq,
                    ts_sec: e.ts.sec,
                    ts_nsec: e.ts.nsec,
                    values,
                };
                let n = repr.emit(out)?;
                if let Some(data) = out.get_mut(villas::HEADER_LEN..n) {
                    villas::write_int_slots(data, values, e.ints);
                }
                Ok(n)
            }
            Format::Raw { width, order } => raw::encode(width, order, values, out),
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Format::OpalAsyncIp => f.write_str("opal-asyncip"),
            Format::VillasBinary => f.write_str("villas-binary"),
            Format::Raw { width, order } => {
                let w = match width {
                    Width::F32 => "f32",
                    Width::F64 => "f64",
                };
                let o = match order {
                    ByteOrder::Little => "le",
                    ByteOrder::Big => "be",
                };
                write!(f, "raw-{w}-{o}")
            }
        }
    }
}

/// The string did not name a format.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownFormat(pub String);

impl fmt::Display for UnknownFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown format {:?}: expected opal-asyncip, villas-binary, raw, raw-f32-le, \
             raw-f32-be, raw-f64-le or raw-f64-be",
            self.0
        )
    }
}

impl std::error::Error for UnknownFormat {}

impl FromStr for Format {
    type Err = UnknownFormat;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let raw = |width, order| Format::Raw { width, order };
        Ok(match s {
            "opal-asyncip" => Format::OpalAsyncIp,
            "villas-binary" => Format::VillasBinary,
            "raw" | "raw-f64-le" => raw(Width::F64, ByteOrder::Little),
            "raw-f64-be" => raw(Width::F64, ByteOrder::Big),
            "raw-f32-le" => raw(Width::F32, ByteOrder::Little),
            "raw-f32-be" => raw(Width::F32, ByteOrder::Big),
            _ => return Err(UnknownFormat(s.to_owned())),
        })
    }
}

/// Panic-free fixed-width field access. A range outside the buffer reads as zeros and writes
/// nothing: callers check lengths first, this only guarantees no panic if they did not.
pub(crate) mod bytes {
    use core::ops::Range;

    #[inline]
    pub fn get<const N: usize>(buf: &[u8], r: Range<usize>) -> [u8; N] {
        buf.get(r)
            .and_then(|s| <[u8; N]>::try_from(s).ok())
            .unwrap_or([0; N])
    }

    #[inline]
    pub fn set<const N: usize>(buf: &mut [u8], r: Range<usize>, v: [u8; N]) {
        if let Some(d) = buf
            .get_mut(r)
            .and_then(|s| <&mut [u8; N]>::try_from(s).ok())
        {
            *d = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_names_round_trip() {
        for s in [
            "opal-asyncip",
            "villas-binary",
            "raw-f32-le",
            "raw-f32-be",
            "raw-f64-le",
            "raw-f64-be",
        ] {
            let f: Format = s.parse().unwrap();
            assert_eq!(f.to_string(), s);
        }
        assert_eq!("raw".parse::<Format>().unwrap().to_string(), "raw-f64-le");
        assert!("opal".parse::<Format>().is_err());
    }

    #[test]
    fn format_serde_names() {
        let f: Format = serde_json::from_str("\"opal-asyncip\"").unwrap();
        assert_eq!(f, Format::OpalAsyncIp);
        let f: Format = serde_json::from_str("\"villas-binary\"").unwrap();
        assert_eq!(f, Format::VillasBinary);
        let f: Format = serde_json::from_str(r#"{"raw":{"width":"f32","order":"big"}}"#).unwrap();
        assert_eq!(
            f,
            Format::Raw {
                width: Width::F32,
                order: ByteOrder::Big
            }
        );
        let f: Format = serde_json::from_str(r#"{"raw":{}}"#).unwrap();
        assert_eq!(f.to_string(), "raw-f64-le");
        assert_eq!(
            serde_json::to_string(&Format::OpalAsyncIp).unwrap(),
            "\"opal-asyncip\""
        );
    }

    #[test]
    fn error_kinds_index_all() {
        for (i, k) in ErrorKind::ALL.iter().enumerate() {
            assert_eq!(*k as usize, i);
        }
    }

    #[test]
    fn villas_reads_the_first_message_and_counts_the_others() {
        let mut buf = [0u8; 64];
        let n1 = Format::VillasBinary
            .encode(7, 1, &[1.0, 2.0], &mut buf)
            .unwrap();
        let n2 = Format::VillasBinary
            .encode(8, 1, &[3.0, 4.0], &mut buf[n1..])
            .unwrap();
        let mut out = [0.0; 4];
        let h = Format::VillasBinary
            .decode(&buf[..n1 + n2], &mut out)
            .unwrap();
        assert_eq!((h.seq, h.count, h.messages), (Some(7), 2, 2));
        assert_eq!(out[..2], [1.0, 2.0]);
        // A bad second message refuses the whole datagram.
        buf[n1] = 0x10;
        assert!(matches!(
            Format::VillasBinary.decode(&buf[..n1 + n2], &mut out),
            Err(WireError::BadVersion { version: 1 })
        ));
    }

    #[test]
    fn villas_integer_slots_carry_counters_exactly_past_2_pow_24() {
        let ints = IntSlots::NONE.with(0).with(2);
        for seq in [
            0u32,
            (1 << 24) + 1,
            (1 << 31) - 1,
            (1 << 31) + 5,
            u32::MAX - 1,
        ] {
            let v = [f64::from(seq), 0.25, -1.0, f64::from(seq)];
            let e = Emit {
                seq,
                source: 2,
                ts: Timestamp { sec: 5, nsec: 6 },
                ints,
            };
            let mut buf = [0u8; 64];
            let n = Format::VillasBinary.encode_with(&e, &v, &mut buf).unwrap();
            let mut out = [0.0; 4];
            let h = Format::VillasBinary
                .decode_with(&buf[..n], &mut out, ints)
                .unwrap();
            assert_eq!(h.ts, Some(Timestamp { sec: 5, nsec: 6 }));
            // Slot 0 as a u32 counter (a negative i32 is the same 32 bits), slot 2 is −1.
            assert_eq!(crate::signals::slot_u32(out[0]), seq, "{seq}");
            assert_eq!(out[2], -1.0);
            assert_eq!(out[1], 0.25);
            // Slot 3 went as an f32: inexact past 2^24 — the reason for integer slots.
            if seq > 1 << 24 {
                assert_ne!(out[3] as u32, seq, "{seq}");
            }
            // The same bytes read without the integer slots are a different number.
            let mut plain = [0.0; 4];
            Format::VillasBinary.decode(&buf[..n], &mut plain).unwrap();
            if seq != 0 {
                assert_ne!(plain[0], out[0]);
            }
        }
    }

    #[test]
    fn empty_villas_datagram_is_truncated() {
        let mut out = [0.0; 4];
        assert_eq!(
            Format::VillasBinary.decode(&[], &mut out),
            Err(WireError::Truncated { needed: 16, got: 0 })
        );
    }

    #[test]
    fn villas_source_index_range() {
        let mut buf = [0u8; 64];
        assert_eq!(
            Format::VillasBinary.encode(1, 256, &[1.0], &mut buf),
            Err(WireError::FieldRange {
                value: 256,
                max: 255
            })
        );
        assert_eq!(
            Format::VillasBinary.encode(1, -1, &[1.0], &mut buf),
            Err(WireError::FieldRange {
                value: -1,
                max: 255
            })
        );
    }
}
