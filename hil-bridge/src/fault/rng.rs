//! The seeded random stream: a SplitMix64 generator (one per direction, seeded from
//! [`FaultSpec::seed`](super::FaultSpec::seed)) and its uniform draws in [0, 1). Each datagram
//! takes a fixed number of values from it (`fate::Draws`), so datagram *i*'s fate depends only
//! on the seed and *i*.

/// SplitMix64: tiny, seedable, good enough for fault draws.
#[derive(Clone, Copy, Debug)]
pub(super) struct Rng(u64);

impl Rng {
    /// A generator in state `state`.
    pub(super) fn new(state: u64) -> Rng {
        Rng(state)
    }

    /// The next 64 random bits.
    pub(super) fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// A uniform draw in [0, 1) from 53 random bits.
pub(super) fn unit(x: u64) -> f64 {
    (x >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
