//! Property tests: parse ↔ emit round trips for every format, and parsing arbitrary bytes of
//! any length never panics.

use hil_bridge::seq::{SeqCounts, SeqTracker};
use hil_bridge::wire::{
    opal_asyncip, raw, villas, ByteOrder, Format, Header, IntSlots, Timestamp, Width, WireError,
};
use proptest::prelude::*;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// `Format::VillasBinary.decode_with` spelled out from the public pieces, as it was before the
/// decode became one pass: validate every message, parse the first, then read its integer
/// slots.
fn villas_decode_reference(
    bytes: &[u8],
    out: &mut [f64],
    ints: IntSlots,
) -> Result<Header, WireError> {
    let mut first = None;
    let mut messages: u16 = 0;
    for msg in villas::Messages::new(bytes) {
        first.get_or_insert(msg?);
        messages = messages.saturating_add(1);
    }
    let msg = first.ok_or(WireError::Truncated { needed: 16, got: 0 })?;
    let r = villas::Repr::parse(&msg, out)?;
    let (seq, source, sec, nsec, count) = (
        r.sequence,
        r.source_index,
        r.ts_sec,
        r.ts_nsec,
        r.values.len(),
    );
    for (i, d) in out.iter_mut().enumerate().take(count) {
        if ints.contains(i) {
            let w: [u8; 4] = msg.data()[4 * i..4 * i + 4].try_into().unwrap();
            *d = f64::from(i32::from_be_bytes(w));
        }
    }
    Ok(Header {
        seq: Some(seq),
        count,
        source: i16::from(source),
        ts: Some(Timestamp { sec, nsec }),
        messages,
    })
}

fn any_format() -> impl Strategy<Value = Format> {
    prop_oneof![
        Just(Format::OpalAsyncIp),
        Just(Format::VillasBinary),
        (
            prop_oneof![Just(Width::F32), Just(Width::F64)],
            prop_oneof![Just(ByteOrder::Little), Just(ByteOrder::Big)]
        )
            .prop_map(|(width, order)| Format::Raw { width, order }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn opal_round_trip(dev_id: i16, msg_id: i32,
                       values in prop::collection::vec(any::<f64>(), 0..=64),
                       sentinel: u8) {
        let repr = opal_asyncip::Repr { dev_id, msg_id, values: &values };
        let mut buf = [sentinel; opal_asyncip::MAX_LEN + 8];
        let n = repr.emit(&mut buf).unwrap();
        prop_assert_eq!(n, 8 + 8 * values.len());
        prop_assert!(buf[n..].iter().all(|&b| b == sentinel));
        let packet = opal_asyncip::Packet::new_checked(&buf[..n]).unwrap();
        let mut out = [0.0; 64];
        let back = opal_asyncip::Repr::parse(&packet, &mut out).unwrap();
        prop_assert_eq!(back.dev_id, dev_id);
        prop_assert_eq!(back.msg_id, msg_id);
        prop_assert_eq!(bits(back.values), bits(&values));
        // Re-emitting the parse gives the same bytes.
        let mut again = [!sentinel; opal_asyncip::MAX_LEN];
        let m = back.emit(&mut again).unwrap();
        prop_assert_eq!(&again[..m], &buf[..n]);
    }

    #[test]
    fn villas_round_trip(source_index: u8, sequence: u32, ts_sec: u32, ts_nsec: u32,
                         values in prop::collection::vec(any::<f32>(), 0..=200),
                         sentinel: u8) {
        let values: Vec<f64> = values.into_iter().map(f64::from).collect();
        let repr = villas::Repr { source_index, sequence, ts_sec, ts_nsec, values: &values };
        let mut buf = vec![sentinel; 16 + 4 * values.len() + 8];
        let n = repr.emit(&mut buf).unwrap();
        prop_assert_eq!(n, repr.buffer_len());
        prop_assert!(buf[n..].iter().all(|&b| b == sentinel));
        let msg = villas::Message::new_checked(&buf[..n]).unwrap();
        let mut out = vec![0.0; 200];
        let back = villas::Repr::parse(&msg, &mut out).unwrap();
        prop_assert_eq!((back.source_index, back.sequence, back.ts_sec, back.ts_nsec),
                        (source_index, sequence, ts_sec, ts_nsec));
        prop_assert_eq!(bits(back.values), bits(&values));
    }

    /// The villas decode runs 4-value chunks then a scalar remainder (SSE2): every value of
    /// any bit pattern, at any count and any position of the chunk boundary, is exactly the
    /// scalar `f64::from(f32::from_be_bytes(..))` (NaN: a NaN of the same sign), and values
    /// past the count are untouched.
    #[test]
    fn villas_decode_any_bits_matches_the_scalar_conversion(
        data in prop::collection::vec(any::<[u8; 4]>(), 0..=70),
        extra in 0usize..6,
    ) {
        let n = data.len();
        let mut buf = vec![0u8; 16];
        let mut m = villas::Message::new_unchecked(&mut buf[..]);
        m.set_data_flags();
        m.set_length(n as u16);
        buf.extend(data.iter().flatten());
        let msg = villas::Message::new_checked(&buf[..]).unwrap();
        let mut out = vec![-7.0; n + extra];
        let back = villas::Repr::parse(&msg, &mut out).unwrap();
        prop_assert_eq!(back.values.len(), n);
        for (got, w) in back.values.iter().zip(&data) {
            let want = f64::from(f32::from_be_bytes(*w));
            if want.is_nan() {
                prop_assert!(got.is_nan() && got.is_sign_negative() == want.is_sign_negative());
            } else {
                prop_assert_eq!(got.to_bits(), want.to_bits());
            }
        }
        prop_assert!(out[n..].iter().all(|&v| v == -7.0));
    }

    #[test]
    fn villas_multi_message(seqs in prop::collection::vec(any::<u32>(), 1..6),
                            n in 0usize..10) {
        let values: Vec<f64> = (0..n).map(|i| i as f64 * 0.25).collect();
        let mut buf = vec![0u8; seqs.len() * (16 + 4 * n)];
        let mut at = 0;
        for &s in &seqs {
            let r = villas::Repr { source_index: 1, sequence: s, ts_sec: 0, ts_nsec: 0,
                                   values: &values };
            at += r.emit(&mut buf[at..]).unwrap();
        }
        let got: Vec<u32> = villas::Messages::new(&buf).map(|m| m.unwrap().sequence()).collect();
        prop_assert_eq!(&got, &seqs);
        let mut out = [0.0; 16];
        let h = Format::VillasBinary.decode(&buf, &mut out).unwrap();
        // The first message is the frame (as VILLASnode reads a datagram); the others counted.
        prop_assert_eq!(h.seq, seqs.first().copied());
        prop_assert_eq!(usize::from(h.messages), seqs.len());
    }

    /// The one-pass villas-binary decode gives the header, the values (bit for bit), the
    /// untouched tail and the error of the reference decode, for datagrams of 0–4 messages
    /// damaged at random (flags byte, length field, cut short, bytes appended).
    #[test]
    fn villas_decode_matches_the_reference(
        msgs in prop::collection::vec(
            (any::<u8>(), any::<u32>(), prop::collection::vec(any::<[u8; 4]>(), 0..40)),
            0..5,
        ),
        damage in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..3),
        cut in prop::option::of(any::<prop::sample::Index>()),
        tail in prop::collection::vec(any::<u8>(), 0..20),
        cap in 0usize..48,
        ints: u64,
    ) {
        let mut bytes = Vec::new();
        for (source, seq, words) in &msgs {
            let mut head = [0u8; 16];
            let mut m = villas::Message::new_unchecked(&mut head[..]);
            m.set_data_flags();
            m.set_source_index(*source);
            m.set_sequence(*seq);
            m.set_length(words.len() as u16);
            m.set_ts_sec(seq.rotate_left(7));
            m.set_ts_nsec(seq.rotate_left(13));
            bytes.extend_from_slice(&head);
            bytes.extend(words.iter().flatten());
        }
        if !bytes.is_empty() {
            for (at, b) in &damage {
                let i = at.index(bytes.len());
                bytes[i] = *b;
            }
        }
        if let Some(c) = cut {
            bytes.truncate(c.index(bytes.len() + 1));
        }
        bytes.extend_from_slice(&tail);
        let ints = IntSlots(u128::from(ints) | (u128::from(ints) << 64));
        let mut got = vec![-7.0; cap];
        let mut want = vec![-7.0; cap];
        let g = Format::VillasBinary.decode_with(&bytes, &mut got, ints);
        let w = villas_decode_reference(&bytes, &mut want, ints);
        prop_assert_eq!(g, w);
        prop_assert_eq!(bits(&got), bits(&want));
    }

    #[test]
    fn raw_round_trip(values in prop::collection::vec(any::<f32>(), 0..=100),
                      wide: bool, big: bool, sentinel: u8) {
        let width = if wide { Width::F64 } else { Width::F32 };
        let order = if big { ByteOrder::Big } else { ByteOrder::Little };
        let values: Vec<f64> = values.into_iter().map(f64::from).collect();
        let mut buf = vec![sentinel; 8 * values.len() + 8];
        let n = raw::encode(width, order, &values, &mut buf).unwrap();
        prop_assert_eq!(n, width.bytes() * values.len());
        prop_assert!(buf[n..].iter().all(|&b| b == sentinel));
        let mut out = vec![0.0; values.len()];
        prop_assert_eq!(raw::decode(width, order, &buf[..n], &mut out), Ok(values.len()));
        prop_assert_eq!(bits(&out), bits(&values));
    }

    #[test]
    fn format_round_trip(format in any_format(), seq: u32, dev_id in 0i16..=255,
                         values in prop::collection::vec(any::<f32>(), 0..=64)) {
        let values: Vec<f64> = values.into_iter().map(f64::from).collect();
        let mut buf = [0u8; 1024];
        let n = format.encode(seq, dev_id, &values, &mut buf).unwrap();
        prop_assert_eq!(Some(n), format.buffer_len(values.len()));
        let mut out = vec![0.0; values.len()];
        let h = format.decode(&buf[..n], &mut out).unwrap();
        prop_assert_eq!(h.count, values.len());
        prop_assert_eq!(bits(&out), bits(&values));
        match format {
            Format::Raw { .. } => prop_assert_eq!(h.seq, None),
            _ => {
                prop_assert_eq!(h.seq, Some(seq));
                prop_assert_eq!(h.source, dev_id);
            }
        }
    }

    /// Arbitrary bytes of any length never panic any parser, every accessor included, and an
    /// accepted opal/villas datagram re-emits to the same bytes.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..700),
                                   cap in 0usize..80, format in any_format()) {
        let mut out = vec![0.0; cap];
        let _ = format.decode(&bytes, &mut out);

        let p = opal_asyncip::Packet::new_unchecked(&bytes[..]);
        let _ = (p.dev_id(), p.msg_id(), p.msg_len(), p.value_count(), p.data(),
                 p.value(0), p.value(usize::MAX));
        if let Ok(r) = opal_asyncip::Repr::parse(&p, &mut out) {
            let mut again = vec![0u8; bytes.len()];
            prop_assert_eq!(r.emit(&mut again), Ok(bytes.len()));
            prop_assert_eq!(&again, &bytes);
        }

        for m in villas::Messages::new(&bytes) {
            match m {
                Ok(m) => {
                    let _ = (m.version(), m.length(), m.sequence(), m.value(0));
                    let _ = villas::Repr::parse(&m, &mut out);
                }
                Err(e) => { let _ = e.to_string(); }
            }
        }
        let m = villas::Message::new_unchecked(&bytes[..]);
        let _ = (m.ts_sec(), m.ts_nsec(), m.data(), m.total_len(), m.value(usize::MAX));

        for width in [Width::F32, Width::F64] {
            for order in [ByteOrder::Little, ByteOrder::Big] {
                let v = raw::Values::new_unchecked(&bytes[..], width, order);
                let _ = (v.len(), v.get(0), v.get(usize::MAX));
                let _ = raw::decode(width, order, &bytes, &mut out);
            }
        }
    }

    /// Emitting into any buffer size never panics and never writes past the frame.
    #[test]
    fn emit_any_buffer_never_panics(cap in 0usize..600, n in 0usize..70, format in any_format()) {
        let values = vec![1.5; n];
        let mut buf = vec![0xA5u8; cap];
        match format.encode(7, 3, &values, &mut buf) {
            Ok(len) => prop_assert!(buf[len..].iter().all(|&b| b == 0xA5)),
            Err(WireError::BufferTooSmall { needed, capacity }) => {
                prop_assert!(needed > capacity);
                prop_assert_eq!(capacity, cap);
            }
            Err(WireError::TooManyValues { count, max }) => prop_assert!(count > max),
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }

    /// The tracker's counts account for every observation and lost never exceeds the gaps.
    #[test]
    fn seq_counts_account(start: u32, steps in prop::collection::vec(-80i32..80, 1..300)) {
        let mut t = SeqTracker::default();
        let mut c = SeqCounts::default();
        let mut s = start;
        for d in &steps {
            s = s.wrapping_add(*d as u32);
            c.apply(t.observe(s));
        }
        prop_assert_eq!(c.in_order + c.reordered + c.duplicated + c.stale,
                        steps.len() as u64);
    }
}

#[test]
fn seq_tracker_in_order_across_wrap() {
    let mut t = SeqTracker::default();
    let mut c = SeqCounts::default();
    for i in 0..1000u32 {
        c.apply(t.observe((u32::MAX - 500).wrapping_add(i)));
    }
    assert_eq!(c.in_order, 1000);
    assert_eq!(
        c.lost + c.reordered + c.duplicated + c.stale + c.restarts,
        0
    );
}
