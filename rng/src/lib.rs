//! SplitMix64 (Steele, Lea and Flood 2014; the generator of Vigna's `splitmix64.c`): the seeded
//! random stream of `hil_bridge::fault` (the fault injector on the link) and of
//! `plant_model::actuation` (the actuation faults of `resync sim --faults` and lockstep SIL).
//! Those two crates must not depend on each other, so the generator is a crate of its own: one
//! implementation, so the same seed gives the same stream in both.
//!
//! Tiny and seedable, good enough for fault draws; not for cryptography. No allocation, no
//! panic, `no_std`.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

/// The SplitMix64 generator: a 64-bit state advanced by the golden-ratio increment, each
/// output a mix of the new state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator in state `state` (the seed). O(1).
    pub const fn new(state: u64) -> SplitMix64 {
        SplitMix64(state)
    }

    /// The next 64 random bits. O(1).
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// The next uniform draw in [0, 1), from the top 53 bits of [`next_u64`](Self::next_u64)
    /// (exact: an integer below 2⁵³ times 2⁻⁵³). O(1).
    #[inline]
    pub fn next_unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::SplitMix64;

    /// The reference outputs of `splitmix64.c` for seed 1477776061723855037 (as rand_xoshiro's
    /// test lists them).
    #[test]
    fn the_reference_stream() {
        let mut r = SplitMix64::new(1477776061723855037);
        let want: [u64; 5] = [
            1985237415132408290,
            2979275885539914483,
            13511426838097143398,
            8488337342461049707,
            15141737807933549159,
        ];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
    }

    #[test]
    fn unit_draws_are_in_0_1_and_are_the_top_53_bits() {
        let mut a = SplitMix64::new(7);
        let mut b = a;
        for _ in 0..10_000 {
            let u = a.next_unit();
            assert!((0.0..1.0).contains(&u));
            let bits = b.next_u64() >> 11;
            assert_eq!(u, bits as f64 / (1u64 << 53) as f64);
        }
    }
}
