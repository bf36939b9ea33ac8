//! Seeded pseudo-random numbers for the simulator.
//!
//! Hand-written rather than a crate: a run must be byte-for-byte reproducible from its seed
//! across releases, and a generator whose output is fixed by this file cannot change under us
//! with a dependency update. xoshiro256++ (Blackman and Vigna) seeded through SplitMix64, and
//! Gaussian samples by the Box-Muller transform.

/// SplitMix64 finaliser: mixes a 64-bit value into a well-distributed one (also used to derive
/// independent sub-seeds from one run seed).
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seeded xoshiro256++ generator.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    /// The second Box-Muller sample, kept for the next call.
    spare_normal: Option<f64>,
}

impl Rng {
    /// A generator whose whole output is fixed by `seed`.
    pub fn new(seed: u64) -> Rng {
        let mut z = seed;
        let mut s = [0u64; 4];
        for v in &mut s {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            *v = mix64(z);
        }
        Rng {
            s,
            spare_normal: None,
        }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (mean 0, sigma 1).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        // 1 - u is in (0, 1]: the logarithm stays finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare_normal = Some(r * s);
        r * c
    }
}

/// Entries in a [`NormalTable`] (a power of two: indexed by random bits).
const NORMAL_TABLE_LEN: usize = 1 << 12;

/// Gaussian noise at the cost of one table lookup: 4096 standard-normal samples drawn once
/// from a fixed seed, indexed by 12 random bits (16 KiB: stays in the L1 cache). The LIDAR needs 1.33 M range-noise samples
/// per simulated second and Box-Muller's logarithm, square root and sine per sample would be
/// a large share of the ray budget; sampling from a 4096-point empirical Gaussian is
/// statistically indistinguishable for range noise (tails are cut near 3.5 sigma).
#[derive(Debug, Clone)]
pub struct NormalTable {
    samples: Box<[f32]>,
}

impl Default for NormalTable {
    fn default() -> Self {
        NormalTable::new()
    }
}

impl NormalTable {
    /// The table (always the same samples).
    pub fn new() -> NormalTable {
        let mut rng = Rng::new(0x05EE_D0F7_AB1E);
        NormalTable {
            samples: (0..NORMAL_TABLE_LEN).map(|_| rng.normal() as f32).collect(),
        }
    }

    /// A standard-normal sample chosen by the low 12 bits of `bits`.
    #[inline]
    pub fn sample(&self, bits: u64) -> f64 {
        f64::from(self.samples[(bits as usize) & (NORMAL_TABLE_LEN - 1)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_normals_are_standard() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let n = 100_000;
        let xs: Vec<f64> = (0..n).map(|_| a.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.02 && (var - 1.0).abs() < 0.02,
            "{mean} {var}"
        );
        assert_ne!(Rng::new(8).next_u64(), Rng::new(7).next_u64());
    }
}
