//! A simulated electromagnetic tracker near the tip, as the paper's Fig. 10 used (an Ascension
//! 3D Guidance sensor): the true tip position plus Gaussian noise of about 1.4 mm RMS.

use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// The sensor's position noise, RMS over the three axes, m (the 3D Guidance's static accuracy
/// is quoted at 1.4 mm RMS).
pub const NOISE_RMS_M: f64 = 0.0014;

/// A seeded tracker: each reading is the truth plus fresh noise.
#[derive(Debug, Clone)]
pub struct EmTracker {
    rng: rand::rngs::StdRng,
}

impl EmTracker {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: rand::rngs::StdRng::seed_from_u64(seed),
        }
    }

    /// A reading of the true position `truth_m` (robot frame, m).
    pub fn read(&mut self, truth_m: [f64; 3]) -> [f64; 3] {
        let sigma = NOISE_RMS_M / 3f64.sqrt();
        truth_m.map(|x| x + sigma * self.rng.sample::<f64, _>(StandardNormal))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_is_about_1_4_mm_rms_and_unbiased() {
        let mut t = EmTracker::new(7);
        let n = 20_000;
        let (mut sq, mut sum) = (0.0, [0.0; 3]);
        for _ in 0..n {
            let r = t.read([0.1, -0.2, 0.3]);
            let d = [r[0] - 0.1, r[1] + 0.2, r[2] - 0.3];
            sq += d.iter().map(|v| v * v).sum::<f64>();
            for k in 0..3 {
                sum[k] += d[k];
            }
        }
        let rms = (sq / f64::from(n)).sqrt();
        assert!((rms - NOISE_RMS_M).abs() < 0.05 * NOISE_RMS_M, "{rms}");
        assert!(sum.iter().all(|s| (s / f64::from(n)).abs() < 1e-4), "{sum:?}");
    }
}
