//! The simulator's one pseudo-random generator, for everything that must be reproducible from
//! a seed: link impairment ([`crate::link::impair`]), wind gusts ([`crate::wind`]) and sensor
//! noise ([`crate::sensors`]).
//!
//! splitmix64 is a counter passed through a mixing function, so a generator can also be
//! started anywhere in its stream ([`SplitMix64::at`]): sensor noise uses that to give the
//! same sample for the same physics step however often it is read. Pure, no allocation.

/// splitmix64 (Steele, Lea & Flood 2014): small, fast, and every seed is a good one.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

/// splitmix64's increment (the golden ratio in 64 bits).
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

impl SplitMix64 {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The generator from `seed` after `draws` draws (the same numbers [`Self::new`] would
    /// give from its `draws + 1`-th on), without drawing them.
    pub fn at(seed: u64, draws: u64) -> Self {
        Self(seed.wrapping_add(draws.wrapping_mul(GAMMA)))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GAMMA);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1), 53 bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal deviate, N(0, 1), by Box–Muller from two uniform draws (the second
    /// deviate of the pair is not kept, so every call takes exactly two draws).
    pub fn next_normal(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64(); // (0, 1]: ln is finite
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The seed of one vehicle's stream `salt` from a run's `seed`: every (vehicle, salt) its own,
/// none correlated with another's, and a vehicle's stream does not depend on how many vehicles
/// there are. Salts in use: 1, 2 link uplink/downlink, 3 wind, 4 sensors.
pub fn vehicle_stream(seed: u64, vehicle: usize, salt: u64) -> u64 {
    let mut g = SplitMix64::new(seed ^ (vehicle as u64).wrapping_mul(0xD1B5_4A32_D192_ED03) ^ (salt << 62));
    g.next_u64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starting_anywhere_gives_the_same_stream() {
        let mut a = SplitMix64::new(42);
        for _ in 0..7 {
            a.next_u64();
        }
        let mut b = SplitMix64::at(42, 7);
        for _ in 0..5 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
    }

    #[test]
    fn normal_deviates_have_zero_mean_and_unit_variance() {
        let mut g = SplitMix64::new(3);
        let n = 200_000;
        let (mut sum, mut sum2, mut beyond_3) = (0.0, 0.0, 0);
        for _ in 0..n {
            let x = g.next_normal();
            assert!(x.is_finite());
            sum += x;
            sum2 += x * x;
            beyond_3 += usize::from(x.abs() > 3.0);
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        // Standard errors: 1/√n = 0.0022 for the mean, √(2/n) = 0.0032 for the variance.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        // P(|x| > 3) = 0.27 %: 540 expected, σ ≈ 23.
        assert!((440..640).contains(&beyond_3), "{beyond_3} beyond 3σ");
    }
}
