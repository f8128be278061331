//! Depth noise: reproducibility, σ(z) = σ₁·z², dropout rate, no wrapping.

use dapf_scene::{DepthNoise, DepthNoiseConfig, DepthNoiseError};

const N: usize = 640 * 480;

fn noise(sigma_at_1m_m: f64, dropout: f64, seed: u64) -> DepthNoise {
    DepthNoise::new(DepthNoiseConfig {
        sigma_at_1m_m,
        dropout,
        seed,
    })
    .unwrap()
}

/// Two frames of a flat wall at `units`, noised in sequence.
fn frames(noise: &mut DepthNoise, units: u16) -> [Vec<u16>; 2] {
    std::array::from_fn(|_| {
        let mut d = vec![units; N];
        noise.apply(&mut d, 0.001);
        d
    })
}

fn mean_std(clean: u16, noisy: &[u16]) -> (f64, f64) {
    let n = noisy.len() as f64;
    let err = |d: &u16| f64::from(*d) - f64::from(clean);
    let mean = noisy.iter().map(err).sum::<f64>() / n;
    let var = noisy.iter().map(|d| (err(d) - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[test]
fn same_seed_same_frames_different_seed_differs() {
    let a = frames(&mut noise(0.001, 0.05, 1), 2000);
    let b = frames(&mut noise(0.001, 0.05, 1), 2000);
    let c = frames(&mut noise(0.001, 0.05, 2), 2000);
    assert_eq!(a, b);
    assert_ne!(a[0], c[0]);
    // The stream continues: successive frames differ.
    assert_ne!(a[0], a[1]);
    // reset() replays it.
    let mut n = noise(0.001, 0.05, 1);
    let _ = frames(&mut n, 2000);
    n.reset();
    assert_eq!(frames(&mut n, 2000), a);
}

#[test]
fn sigma_grows_with_depth_squared() {
    let mut n = noise(0.001, 0.0, 3);
    for (units, sigma_units) in [(1000u16, 1.0), (2000, 4.0), (3000, 9.0), (5000, 25.0)] {
        let mut d = vec![units; N];
        n.apply(&mut d, 0.001);
        let (mean, std) = mean_std(units, &d);
        // Rounding to whole units adds a variance of 1/12.
        let expected = (sigma_units * sigma_units + 1.0 / 12.0_f64).sqrt();
        assert!(
            mean.abs() < 0.05 * expected.max(1.0),
            "z {units}: mean {mean}"
        );
        assert!(
            (std / expected - 1.0).abs() < 0.05,
            "z {units}: σ {std} vs {expected}"
        );
        assert!(d.iter().all(|&v| v != 0));
    }
    // Depth units other than mm: σ in metres is the same.
    let mut d = vec![20_000u16; N]; // 2 m in 0.1 mm
    n.apply(&mut d, 1e-4);
    let (_, std) = mean_std(20_000, &d);
    assert!((std / 40.0 - 1.0).abs() < 0.05, "σ {std} vs 40");
}

#[test]
fn dropout_rate_and_empty_pixels() {
    let mut n = noise(0.001, 0.1, 4);
    let mut d: Vec<u16> = (0..N).map(|i| if i % 2 == 0 { 1500 } else { 0 }).collect();
    n.apply(&mut d, 0.001);
    let valid = N / 2;
    let dropped = d.iter().step_by(2).filter(|&&v| v == 0).count();
    let rate = dropped as f64 / valid as f64;
    assert!((rate - 0.1).abs() < 0.005, "dropout rate {rate}");
    assert!(d.iter().skip(1).step_by(2).all(|&v| v == 0));
    // No dropout: nothing valid becomes 0.
    let mut n = noise(0.001, 0.0, 4);
    let mut d = vec![1500u16; N];
    n.apply(&mut d, 0.001);
    assert!(d.iter().all(|&v| v != 0));
    // Always drop.
    let mut n = noise(0.0, 1.0, 4);
    let mut d = vec![1500u16; N];
    n.apply(&mut d, 0.001);
    assert!(d.iter().all(|&v| v == 0));
}

#[test]
fn large_noise_saturates_instead_of_wrapping() {
    // Near the top of the range: σ ≈ 1000 units at 65000 (σ₁·scale·z² units).
    let mut n = noise(1000.0 / 65_000f64.powi(2) / 0.001, 0.0, 5);
    let mut d = vec![65_000u16; N];
    n.apply(&mut d, 0.001);
    assert!(d.iter().filter(|&&v| v == u16::MAX).count() > N / 8);
    assert!(d.iter().all(|&v| v > 60_000), "a high value wrapped");
    // Near the bottom: σ = 9 units at 3 units.
    let mut n = noise(1000.0, 0.0, 5);
    let mut d = vec![3u16; N];
    n.apply(&mut d, 0.001);
    assert!(d.iter().filter(|&&v| v == 1).count() > N / 8);
    assert!(
        d.iter().all(|&v| (1..100).contains(&v)),
        "a low value wrapped or read 0"
    );
    // Zero σ: unchanged.
    let mut n = noise(0.0, 0.0, 5);
    let mut d = vec![1234u16; 1000];
    n.apply(&mut d, 0.001);
    assert!(d.iter().all(|&v| v == 1234));
}

#[test]
fn config_validation() {
    assert!(DepthNoise::new(DepthNoiseConfig::default()).is_ok());
    for (sigma, dropout, err) in [
        (-0.001, 0.0, DepthNoiseError::Sigma(-0.001)),
        (f64::INFINITY, 0.0, DepthNoiseError::Sigma(f64::INFINITY)),
        (0.001, 1.5, DepthNoiseError::Dropout(1.5)),
    ] {
        let config = DepthNoiseConfig {
            sigma_at_1m_m: sigma,
            dropout,
            seed: 0,
        };
        assert_eq!(DepthNoise::new(config).unwrap_err(), err);
    }
    let config = DepthNoiseConfig {
        dropout: f64::NAN,
        ..DepthNoiseConfig::default()
    };
    assert!(DepthNoise::new(config)
        .unwrap_err()
        .to_string()
        .contains("dropout"));
}
