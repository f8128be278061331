//! Depth noise of a structured-light / active-stereo camera (RealSense-like): Gaussian
//! error with σ(z) = σ₁·z² (σ₁ = σ at 1 m) and random dropouts, reproducible from a seed.

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Noise settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthNoiseConfig {
    /// Standard deviation of the depth error at 1 m, m; it grows with z². Default 0.001.
    pub sigma_at_1m_m: f64,
    /// Probability that a valid pixel reads 0, in [0, 1]. Default 0.
    pub dropout: f64,
    /// Seed of the ChaCha8 stream. Default 0.
    pub seed: u64,
}

impl Default for DepthNoiseConfig {
    fn default() -> Self {
        Self {
            sigma_at_1m_m: 0.001,
            dropout: 0.0,
            seed: 0,
        }
    }
}

/// Why a [`DepthNoiseConfig`] is invalid.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DepthNoiseError {
    /// `sigma_at_1m_m` is negative or not finite.
    #[error("sigma_at_1m_m = {0} must be finite and >= 0")]
    Sigma(f64),
    /// `dropout` is outside [0, 1].
    #[error("dropout = {0} must be within [0, 1]")]
    Dropout(f64),
}

impl DepthNoiseConfig {
    /// Checks `σ₁ ≥ 0` and `dropout ∈ [0, 1]`, both finite.
    ///
    /// # Errors
    /// [`DepthNoiseError`] naming the first bad setting.
    pub fn validate(&self) -> Result<(), DepthNoiseError> {
        if !(self.sigma_at_1m_m.is_finite() && self.sigma_at_1m_m >= 0.0) {
            return Err(DepthNoiseError::Sigma(self.sigma_at_1m_m));
        }
        if !(0.0..=1.0).contains(&self.dropout) {
            return Err(DepthNoiseError::Dropout(self.dropout));
        }
        Ok(())
    }
}

/// Bins of the tabulated inverse normal CDF (the top 12 bits of a 32-bit draw).
const BINS: usize = 1 << 12;
/// Bits of a draw that interpolate within a bin.
const FRACTION_BITS: u32 = 32 - 12;

/// Applies [`DepthNoiseConfig`] to depth images, frame after frame. The random stream
/// continues across frames, so successive frames differ; the same seed and the same frames
/// give the same output. Allocates only in [`DepthNoise::new`].
#[derive(Clone, Debug)]
pub struct DepthNoise {
    config: DepthNoiseConfig,
    rng: ChaCha8Rng,
    /// Standard normal quantiles: bin i spans `[q, q + slope]` linearly.
    quantiles: Box<[[f32; 2]; BINS]>,
    /// A 32-bit draw below this drops the pixel.
    dropout_below: u64,
}

impl DepthNoise {
    /// Validates `config` and seeds the stream.
    ///
    /// # Errors
    /// [`DepthNoiseError`] when `config` is invalid.
    pub fn new(config: DepthNoiseConfig) -> Result<Self, DepthNoiseError> {
        config.validate()?;
        Ok(Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            quantiles: quantile_table(),
            dropout_below: (config.dropout * 2f64.powi(32)) as u64,
        })
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &DepthNoiseConfig {
        &self.config
    }

    /// Restarts the random stream from the seed.
    pub fn reset(&mut self) {
        self.rng = ChaCha8Rng::seed_from_u64(self.config.seed);
    }

    /// Adds noise to every non-zero pixel of `depth` (units of `depth_scale_m` metres,
    /// which must be finite and > 0). A valid pixel stays within 1..=65535 unless it drops
    /// out to 0; empty pixels stay 0 and draw no random numbers. Does not allocate.
    pub fn apply(&mut self, depth: &mut [u16], depth_scale_m: f64) {
        debug_assert!(depth_scale_m.is_finite() && depth_scale_m > 0.0);
        // σ in units at z units: σ₁·(z·scale)² / scale.
        let k = (self.config.sigma_at_1m_m * depth_scale_m) as f32;
        let dropout = self.dropout_below > 0;
        let scale = 1.0 / (1u32 << FRACTION_BITS) as f32;
        for d in depth.iter_mut().filter(|d| **d != 0) {
            if dropout && u64::from(self.rng.next_u32()) < self.dropout_below {
                *d = 0;
                continue;
            }
            let draw = self.rng.next_u32();
            let [q, slope] = self.quantiles[(draw >> FRACTION_BITS) as usize];
            let n = q + slope * (draw & ((1 << FRACTION_BITS) - 1)) as f32 * scale;
            let z = f32::from(*d);
            *d = (z + k * z * z * n + 0.5).clamp(1.0, 65535.0) as u16;
        }
    }
}

/// The table behind the normal draws: bin i holds (Φ⁻¹(i/BINS), its increment to the next
/// quantile). The two tail bins, which would reach ±∞, are stretched so that their mean
/// equals the true conditional mean of the tail.
fn quantile_table() -> Box<[[f32; 2]; BINS]> {
    let n = BINS as f64;
    let q = |i: usize| inverse_normal_cdf(i as f64 / n);
    let q1 = q(1);
    let tail_mean = -(-0.5 * q1 * q1).exp() / (2.0 * std::f64::consts::PI).sqrt() * n;
    let q0 = 2.0 * tail_mean - q1;
    let quantile = |i: usize| match i {
        0 => q0,
        i if i == BINS => -q0,
        i => q(i),
    };
    let table: Vec<[f32; 2]> = (0..BINS)
        .map(|i| {
            let (lo, hi) = (quantile(i), quantile(i + 1));
            [lo as f32, (hi - lo) as f32]
        })
        .collect();
    table
        .into_boxed_slice()
        .try_into()
        .expect("the table has BINS entries")
}

/// Φ⁻¹(p) for p ∈ (0, 1), Acklam's rational approximation (relative error < 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.02425;
    let tail = |p: f64| {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail(p)
    } else if p > 1.0 - P_LOW {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_cdf_matches_known_quantiles() {
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959_963_984_540_054),
            (0.841_344_746_068_543, 1.0),
            (0.001, -3.090_232_306_167_813),
        ] {
            assert!((inverse_normal_cdf(p) - z).abs() < 1e-8, "p = {p}");
        }
    }

    #[test]
    fn table_distribution_is_standard_normal() {
        // The table's exact mean and variance (each bin uniform between its quantiles).
        let table = quantile_table();
        let (mut mean, mut var) = (0.0, 0.0);
        for &[q, s] in table.iter() {
            let (q, s) = (f64::from(q), f64::from(s));
            mean += (q + s / 2.0) / BINS as f64;
            var += (q * q + q * s + s * s / 3.0) / BINS as f64;
        }
        assert!(mean.abs() < 1e-6, "mean {mean}");
        assert!((var - 1.0).abs() < 2e-3, "variance {var}");
    }
}
