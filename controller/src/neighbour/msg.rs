//! The neighbour message: what one agent publishes every period for its out-neighbours
//! (eqs 9/11 read ω_nj and V_nj of each in-neighbour j), and its 40-byte wire form.
//!
//! ```text
//! 0..4   magic "RSN1"          (refused otherwise)
//! 4..6   from: u16 LE          the publishing agent, 0-based follower index
//! 6..8   reserved, 0
//! 8..16  k: u64 LE             the plant period of the frame the values come from
//! 16..24 t_s: f64 LE           that frame's plant time t_sim, s
//! 24..32 omega_n: f64 LE       ω_nj, rad/s
//! 32..40 v_n: f64 LE           V_nj, V
//! ```

/// Bytes of an encoded [`StateMsg`].
pub const MSG_LEN: usize = 40;
const MAGIC: [u8; 4] = *b"RSN1";

/// One agent's state at one plant period, as its neighbours receive it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StateMsg {
    /// The publishing agent (0-based follower index of the graph).
    pub from: u16,
    /// Plant period k of the frame the values were measured in (round(t_sim / period)).
    pub k: u64,
    /// Plant time of that frame, s.
    pub t_s: f64,
    /// ω_nj, rad/s.
    pub omega_n: f64,
    /// V_nj, V.
    pub v_n: f64,
}

/// Why bytes are not a [`StateMsg`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MsgError {
    /// Not [`MSG_LEN`] bytes.
    #[error("neighbour message of {0} bytes (expected 40)")]
    Length(usize),
    /// The first four bytes are not `RSN1`.
    #[error("neighbour message without the RSN1 magic")]
    Magic,
    /// A value is NaN or infinite.
    #[error("neighbour message with a non-finite value")]
    NonFinite,
}

impl StateMsg {
    /// The wire form. O(1).
    pub fn encode(&self) -> [u8; MSG_LEN] {
        let mut b = [0u8; MSG_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4..6].copy_from_slice(&self.from.to_le_bytes());
        b[8..16].copy_from_slice(&self.k.to_le_bytes());
        b[16..24].copy_from_slice(&self.t_s.to_le_bytes());
        b[24..32].copy_from_slice(&self.omega_n.to_le_bytes());
        b[32..40].copy_from_slice(&self.v_n.to_le_bytes());
        b
    }

    /// Reads the wire form; refuses a wrong length, magic or a non-finite value. O(1).
    pub fn decode(b: &[u8]) -> Result<StateMsg, MsgError> {
        if b.len() != MSG_LEN {
            return Err(MsgError::Length(b.len()));
        }
        if b[0..4] != MAGIC {
            return Err(MsgError::Magic);
        }
        let u64_at = |o: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[o..o + 8]);
            u64::from_le_bytes(w)
        };
        let m = StateMsg {
            from: u16::from_le_bytes([b[4], b[5]]),
            k: u64_at(8),
            t_s: f64::from_bits(u64_at(16)),
            omega_n: f64::from_bits(u64_at(24)),
            v_n: f64::from_bits(u64_at(32)),
        };
        if !(m.t_s.is_finite() && m.omega_n.is_finite() && m.v_n.is_finite()) {
            return Err(MsgError::NonFinite);
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let m = StateMsg {
            from: 3,
            k: 12_345,
            t_s: 12.345,
            omega_n: 314.2,
            v_n: 341.7,
        };
        let b = m.encode();
        assert_eq!(StateMsg::decode(&b), Ok(m));
        assert_eq!(StateMsg::decode(&b[..39]), Err(MsgError::Length(39)));
        let mut bad = b;
        bad[0] = b'X';
        assert_eq!(StateMsg::decode(&bad), Err(MsgError::Magic));
        let nan = StateMsg { v_n: f64::NAN, ..m };
        assert_eq!(StateMsg::decode(&nan.encode()), Err(MsgError::NonFinite));
    }
}
