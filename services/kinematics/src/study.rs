//! The singularity study of the thesis's §8.1 (Tables 8.1–8.3): configurations sampled on
//! each characterised singular set (f, g, h of eq. 7.15), judged singular (|det J| ≤ s0,
//! the thesis's Ψ, eq. 2.7) by the decoupled model and by the conventional TCP model.
//!
//! Each sample draws every joint uniformly in [−π, π], then sets the set's own joint (q3 for
//! f, q5 for g, q2 for h) to one of the two zeros of its factor. Every factor is a sinusoid
//! without offset in its joint, `F(q) = F(0)·cos q + F(π/2)·sin q`, so the zeros come from
//! two evaluations of the model itself: exact, not a grid search as in the thesis.

use nalgebra::Matrix6;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::fk::{forward_kinematics_unchecked, tcp_jacobian};
use crate::{DecoupledModel, Model, Singularity, Workspace, FACTOR_JOINTS};

/// What to sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StudyConfig {
    /// Configurations per singular set.
    pub samples: usize,
    /// Threshold s0: |det J| ≤ s0 counts as singular.
    pub s0: f64,
    /// Seed of the sampler (same seed, same report).
    pub seed: u64,
}

/// Why a study cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StudyError {
    /// No samples requested.
    #[error("samples must be at least 1")]
    NoSamples,
    /// s0 is negative or not finite.
    #[error("s0 = {0} must be finite and >= 0")]
    BadThreshold(f64),
}

/// Statistics of one model's determinant over one singular set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetStats {
    /// Share of samples with |det| ≤ s0, %.
    pub singular_pct: f64,
    /// Mean of det.
    pub mean: f64,
    /// Standard deviation of det.
    pub std: f64,
    /// Largest det.
    pub max: f64,
    /// Smallest det.
    pub min: f64,
}

/// One singular set judged by both models.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetStudy {
    /// The decoupled model's |J| = |J11|·|J22|.
    pub decoupled: DetStats,
    /// The conventional geometric TCP Jacobian's determinant.
    pub tcp: DetStats,
}

/// The whole study.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StudyReport {
    /// The threshold used.
    pub s0: f64,
    /// Samples per set.
    pub samples: usize,
    /// f(q3) = 0 (Table 8.1).
    pub f: SetStudy,
    /// g(q5) = 0 (Table 8.2).
    pub g: SetStudy,
    /// h(q2, q3) = 0 (Table 8.3).
    pub h: SetStudy,
}

#[derive(Clone, Copy)]
enum Set {
    F,
    G,
    H,
}

impl Set {
    fn joint(self) -> usize {
        let [h, f, g] = FACTOR_JOINTS;
        match self {
            Set::F => f,
            Set::G => g,
            Set::H => h,
        }
    }

    fn factor(self, s: &Singularity) -> f64 {
        match self {
            Set::F => s.f_q3,
            Set::G => s.g_q5,
            Set::H => s.h_q2q3,
        }
    }
}

/// Runs the study (Tables 8.1–8.3) on a UR-type model.
pub fn singularity_study(
    model: &Model,
    dec: &DecoupledModel,
    cfg: &StudyConfig,
) -> Result<StudyReport, StudyError> {
    if cfg.samples == 0 {
        return Err(StudyError::NoSamples);
    }
    if !(cfg.s0.is_finite() && cfg.s0 >= 0.0) {
        return Err(StudyError::BadThreshold(cfg.s0));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut ws = Workspace::new(model);
    let mut run = |set: Set| {
        let mut dets = (
            Vec::with_capacity(cfg.samples),
            Vec::with_capacity(cfg.samples),
        );
        let mut jd = Matrix6::zeros();
        for _ in 0..cfg.samples {
            let mut q = [0.0; 6];
            for v in &mut q {
                *v = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            }
            q[set.joint()] = factor_zero(model, dec, &mut ws, &mut q, set, rng.random());
            forward_kinematics_unchecked(model, &mut ws, &q);
            dets.0.push(dec.jacobian(&ws, &mut jd).det());
            tcp_jacobian(model, &mut ws);
            dets.1
                .push(Matrix6::from_iterator(ws.jacobian().iter().copied()).determinant());
        }
        SetStudy {
            decoupled: stats(&dets.0, cfg.s0),
            tcp: stats(&dets.1, cfg.s0),
        }
    };
    Ok(StudyReport {
        s0: cfg.s0,
        samples: cfg.samples,
        f: run(Set::F),
        g: run(Set::G),
        h: run(Set::H),
    })
}

/// A zero of the set's factor in its own joint, the others as in `q`.
fn factor_zero(
    model: &Model,
    dec: &DecoupledModel,
    ws: &mut Workspace,
    q: &mut [f64; 6],
    set: Set,
    second: bool,
) -> f64 {
    let mut eval = |x: f64| {
        q[set.joint()] = x;
        forward_kinematics_unchecked(model, ws, q);
        set.factor(&dec.singularity(ws))
    };
    let (c, s) = (eval(0.0), eval(std::f64::consts::FRAC_PI_2));
    // c·cos x + s·sin x = 0 at x = atan2(−c, s) and that + π.
    let x = (-c).atan2(s);
    if second {
        x - std::f64::consts::PI * x.signum()
    } else {
        x
    }
}

fn stats(v: &[f64], s0: f64) -> DetStats {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    DetStats {
        singular_pct: 100.0 * v.iter().filter(|x| x.abs() <= s0).count() as f64 / n,
        mean,
        std: var.sqrt(),
        max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        min: v.iter().copied().fold(f64::INFINITY, f64::min),
    }
}
