//! Freshness of a neighbour's message (`docs/distributed.md`, "Security"): a captured and
//! replayed message, a duplicate, or one forged far into the future is refused before the law
//! sees it.
//!
//! A message's sequence is `k`, **the plant period** its values were measured in, and its time
//! `t_s` that period's plant time: both come from the plant's frames, not from the agent's
//! process. So a restarted agent needs no epoch or nonce: its first message carries the
//! plant's current period, newer than anything it sent before it died, and is taken at once.
//! Agent i accepts neighbour j's message m, given the last one accepted from j (`last`) and
//! its own period `own_k`, when
//!
//! 1. `round(t_s / h) = k` — the time is the sequence's period (refused: `bad_time`);
//! 2. `k ≤ own_k + MAX_AHEAD_PERIODS` — not from further ahead than a neighbour on the same
//!    plant can be (refused: `ahead`): without this bound one forged or replayed message of a
//!    late period would make every genuine message "not newer" until the plant got there;
//! 3. `k > last.k` — strictly newer than the last accepted (refused: `not_newer`: a replay, a
//!    duplicate, a reordered message). With 1, its time is later too.
//!
//! A plant restarted under running agents (its time back to 0) is the one case where genuine
//! messages go back: an accepted message further ahead of the agent's own period than the
//! window can only mean that, and the neighbour's slot is then emptied (`resets`) so the new
//! run's messages are taken.

use super::StateMsg;

/// How far ahead of the agent's own plant period a neighbour's message may be, periods (1 s
/// at 1 kHz). A neighbour on the same plant is ahead by the few periods one agent's frame
/// comes before another's, or by an agent's own stall; one second ahead is no neighbour.
pub const MAX_AHEAD_PERIODS: u64 = 1000;

/// Why a message was refused ([`judge`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stale {
    /// Its plant time is not its period's.
    BadTime,
    /// More than [`MAX_AHEAD_PERIODS`] ahead of the agent.
    Ahead,
    /// Not newer than the last accepted.
    NotNewer,
}

/// The plant period of plant time `t_s` with period `h`, s: `round(t_s / h)`, 0 before 0.
/// O(1).
pub fn period(t_s: f64, h: f64) -> u64 {
    (t_s / h).round().max(0.0) as u64
}

/// Whether `m` may be taken (module doc), given the last accepted message of its sender and
/// the agent's own period. O(1).
pub fn judge(m: &StateMsg, last: Option<&StateMsg>, own_k: u64, h: f64) -> Result<(), Stale> {
    if period(m.t_s, h) != m.k || m.t_s < 0.0 {
        return Err(Stale::BadTime);
    }
    if m.k > own_k.saturating_add(MAX_AHEAD_PERIODS) {
        return Err(Stale::Ahead);
    }
    if last.is_some_and(|l| m.k <= l.k) {
        return Err(Stale::NotNewer);
    }
    Ok(())
}

/// Whether the last accepted message (`last`) is further ahead of the agent's own period than
/// any accepted one can be: the plant's time went back (module doc). O(1).
pub fn plant_went_back(last: &StateMsg, own_k: u64) -> bool {
    last.k > own_k.saturating_add(MAX_AHEAD_PERIODS)
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 1e-3;

    fn m(k: u64) -> StateMsg {
        StateMsg {
            from: 1,
            k,
            t_s: k as f64 * H,
            omega_n: 314.0,
            v_n: 340.0,
        }
    }

    #[test]
    fn the_window() {
        let last = m(100);
        assert_eq!(judge(&m(101), Some(&last), 100, H), Ok(()));
        assert_eq!(judge(&m(0), None, 0, H), Ok(()), "the first message");
        // A replay, a duplicate.
        assert_eq!(judge(&m(50), Some(&last), 100, H), Err(Stale::NotNewer));
        assert_eq!(judge(&m(100), Some(&last), 100, H), Err(Stale::NotNewer));
        // A time that is not its sequence's, forwards or back, or before the plant's 0.
        let forged = StateMsg {
            t_s: 0.050,
            ..m(101)
        };
        assert_eq!(judge(&forged, Some(&last), 100, H), Err(Stale::BadTime));
        let early = StateMsg { t_s: -1.0, ..m(0) };
        assert_eq!(judge(&early, None, 0, H), Err(Stale::BadTime));
        // From the future: refused even as the first message (it would lock the real one
        // out), accepted at the window's edge.
        assert_eq!(judge(&m(1_101), Some(&last), 100, H), Err(Stale::Ahead));
        assert_eq!(judge(&m(1_001), None, 0, H), Err(Stale::Ahead));
        assert_eq!(judge(&m(1_100), Some(&last), 100, H), Ok(()));
        assert_eq!(judge(&m(u64::MAX), None, 0, H), Err(Stale::Ahead));
    }

    #[test]
    fn a_plant_restart_is_told_from_a_neighbour_ahead() {
        assert!(!plant_went_back(&m(5_000), 4_500));
        assert!(plant_went_back(&m(5_000), 3));
    }
}
