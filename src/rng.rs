//! Seeded, splittable random streams.
//!
//! Every unit of parallel work (a block of independent chains, one Markov chain, one Brownian trajectory)
//! owns a stream derived from the user seed and the unit's global index, never from the thread that runs it.
//! That is what makes a seed give identical results with any number of threads.

use rand_xoshiro::rand_core::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// SplitMix64 finaliser: a bijective mixer, used only to decorrelate (seed, stream) pairs.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

pub struct Stream {
    inner: Xoshiro256PlusPlus,
}

impl Stream {
    /// Stream number `stream` of the family selected by `seed` (and a `purpose` tag so that, for example,
    /// the initial configurations and the dynamics of one trajectory never share random numbers).
    pub fn new(seed: u64, purpose: u64, stream: u64) -> Self {
        let key = mix64(mix64(seed ^ mix64(purpose)) ^ mix64(stream.wrapping_add(0xD1B5_4A32_D192_ED03)));
        Stream { inner: Xoshiro256PlusPlus::seed_from_u64(key) }
    }

    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// Uniform on [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform on (0, 1]: safe as the argument of a logarithm.
    #[cfg(test)]
    #[inline]
    pub fn uniform_open0(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform integer in [0, n) (Lemire's multiply-shift; the bias is below 2^-32 for the n used here).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// Standard normal deviate (ziggurat of rand_distr).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        use rand_distr::Distribution;
        rand_distr::StandardNormal.sample(&mut self.inner)
    }

    /// A uniformly distributed unit vector in 3D (Marsaglia 1972).
    #[inline]
    pub fn unit_sphere(&mut self) -> [f64; 3] {
        loop {
            let x = 2.0 * self.uniform() - 1.0;
            let y = 2.0 * self.uniform() - 1.0;
            let s = x * x + y * y;
            if s < 1.0 {
                let f = 2.0 * (1.0 - s).sqrt();
                return [x * f, y * f, 1.0 - 2.0 * s];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_repeat() {
        let mut a = Stream::new(1, 0, 0);
        let mut b = Stream::new(1, 0, 1);
        let mut c = Stream::new(1, 0, 0);
        let xa: Vec<u64> = (0..4).map(|_| a.next_u64()).collect();
        let xb: Vec<u64> = (0..4).map(|_| b.next_u64()).collect();
        let xc: Vec<u64> = (0..4).map(|_| c.next_u64()).collect();
        assert_ne!(xa, xb);
        assert_eq!(xa, xc);
    }

    #[test]
    fn uniform_moments() {
        let mut s = Stream::new(7, 0, 0);
        let n = 200_000;
        let mean: f64 = (0..n).map(|_| s.uniform()).sum::<f64>() / n as f64;
        // sigma of the mean is sqrt(1/12/n) = 6.5e-4; 5 sigma
        assert!((mean - 0.5).abs() < 3.3e-3);
    }
}
