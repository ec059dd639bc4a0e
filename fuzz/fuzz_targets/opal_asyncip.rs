//! `opal-asyncip`: parsing never panics, and an accepted frame re-emits to the same bytes.
#![no_main]
use hil_bridge::wire::opal_asyncip::{Packet, Repr, MAX_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let p = Packet::new_unchecked(data);
    let _ = (p.dev_id(), p.msg_id(), p.msg_len(), p.value(0), p.data());
    let mut out = [0.0f64; 64];
    if let Ok(r) = Repr::parse(&p, &mut out) {
        let mut again = [0u8; MAX_LEN];
        let n = r.emit(&mut again).expect("a parsed frame emits");
        assert_eq!(&again[..n], data);
    }
});
