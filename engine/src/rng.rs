//! SplitMix64, the deterministic stream `shared/bench-scenes.md` defines. One implementation
//! for the noise fill, the tests' data, the benchmark scenes and the synthetic dataset, so a
//! scene generated anywhere in the project is the same scene.

/// SplitMix64 (Steele, Lea and Flood): `state += φ·2^64`, then two xor-shift-multiply rounds.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A stream starting from `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The internal state: `SplitMix64::from_state(s.state())` continues the stream exactly
    /// where `s` is (training checkpoints save it).
    pub fn state(&self) -> u64 {
        self.state
    }

    /// A stream continuing from a saved [`Self::state`].
    pub fn from_state(state: u64) -> Self {
        Self { state }
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// The high 32 bits of the next draw.
    pub fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }

    /// Uniform in `[0, 1)` with 24 bits: `(next_u64 >> 40) / 2^24`, as the bench scenes define.
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[a, b)`: `a + (b − a)·f32()`.
    pub fn range(&mut self, a: f32, b: f32) -> f32 {
        a + (b - a) * self.f32()
    }
}

#[cfg(test)]
mod tests {
    use super::SplitMix64;

    #[test]
    fn matches_the_published_splitmix64_stream() {
        // Reference values of SplitMix64 seeded with 1234567 (from the algorithm's reference C).
        let mut rng = SplitMix64::new(1_234_567);
        assert_eq!(rng.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(rng.next_u64(), 3_203_168_211_198_807_973);
    }

    #[test]
    fn a_saved_state_continues_the_stream() {
        let mut a = SplitMix64::new(99);
        a.next_u64();
        let mut b = SplitMix64::from_state(a.state());
        assert_eq!((a.next_u64(), a.next_u64()), (b.next_u64(), b.next_u64()));
    }
}
