//! Weighted damped least squares (wDLS), the velocity IK of the DLS-APF controller
//! (thesis eq. 5.13–5.15).
//!
//! With diagonal weights W_q (joints) and W_x (task), the weighted Jacobian is
//! Ĵ = W_x^½ · J · W_q^-½ and the solution is
//! q̇ = W_q^-½ · Σ_i σ_i/(σ_i² + λ²) · v_i u_iᵀ · W_x^½ · ẋ (eq. 5.14, 5.15),
//! with the damping raised only near a singularity (Maciejewski–Klein):
//! λ² = (1 − (σ_min/ε)²)·λ_max² when σ_min < ε, else 0.
//!
//! **Implementation note:** instead of an SVD of the 6×n matrix Ĵ we take the symmetric
//! eigen-decomposition of the 6×6 matrix ĴĴᵀ = U Σ² Uᵀ, which has the same U and σ², and use
//! V·Σ = Ĵᵀ·U: q̇ = W_q^-½ Ĵᵀ U (Σ² + λ²)⁻¹ Uᵀ W_x^½ ẋ. Identical result, fixed-size, and no
//! heap allocation after [`Wdls::new`].

use nalgebra::{Matrix6, Matrix6xX, SymmetricEigen, Vector6};

/// Damping parameters of the wDLS inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WdlsParams {
    /// ε: smallest singular value below which damping starts.
    pub singular_value_threshold: f64,
    /// λ_max: damping at an exact singularity.
    pub max_damping: f64,
}

impl Default for WdlsParams {
    fn default() -> Self {
        Self {
            singular_value_threshold: 0.05,
            max_damping: 0.05,
        }
    }
}

/// What one wDLS solve found.
#[derive(Clone, Copy, Debug, PartialEq)]
#[must_use]
pub struct WdlsReport {
    /// Smallest singular value of the weighted Jacobian.
    pub sigma_min: f64,
    /// The damping λ used.
    pub damping: f64,
}

/// Reusable wDLS solver for an n-joint chain.
#[derive(Clone, Debug)]
pub struct Wdls {
    weighted: Matrix6xX<f64>,
}

impl Wdls {
    /// Scratch space for `dof` joints.
    #[must_use]
    pub fn new(dof: usize) -> Self {
        Self {
            weighted: Matrix6xX::zeros(dof),
        }
    }

    /// q̇ = J†·ẋ with the weighted damped pseudo-inverse (eq. 5.13–5.15) into `q_dot`.
    /// `weights_q` (one per joint) and `weights_x` must be positive; `j`, `weights_q` and
    /// `q_dot` must have the solver's joint count (checked in debug builds).
    pub fn solve(
        &mut self,
        j: &Matrix6xX<f64>,
        weights_q: &[f64],
        weights_x: &[f64; 6],
        params: &WdlsParams,
        x_dot: &Vector6<f64>,
        q_dot: &mut [f64],
    ) -> WdlsReport {
        let n = self.weighted.ncols();
        debug_assert_eq!(j.ncols(), n);
        debug_assert_eq!(weights_q.len(), n);
        debug_assert_eq!(q_dot.len(), n);
        let sx = Vector6::from_fn(|r, _| weights_x[r].sqrt());
        let mut a = Matrix6::zeros();
        for (c, wq) in weights_q.iter().enumerate() {
            let sq = wq.sqrt();
            let mut col = self.weighted.column_mut(c);
            col.copy_from(&j.column(c).component_mul(&sx));
            col /= sq;
            a += &col * col.transpose();
        }
        let eig = SymmetricEigen::new(a);
        let rank = n.min(6);
        let mut sorted = eig.eigenvalues.map(|e| e.max(0.0));
        sorted.as_mut_slice().sort_by(|x, y| y.total_cmp(x));
        let sigma_min = sorted[rank - 1].sqrt();
        let eps = params.singular_value_threshold;
        let lambda2 = if sigma_min < eps {
            (1.0 - (sigma_min / eps).powi(2)) * params.max_damping.powi(2)
        } else {
            0.0
        };
        let xw = x_dot.component_mul(&sx);
        let mut y = Vector6::zeros();
        for i in 0..6 {
            let s2 = eig.eigenvalues[i].max(0.0);
            let den = s2 + lambda2;
            // Directions with σ = λ = 0 lie in the null space: the pseudo-inverse drops them.
            if den > 1e-300 {
                let ui = eig.eigenvectors.column(i);
                y += ui * (ui.dot(&xw) / den);
            }
        }
        for (c, out) in q_dot.iter_mut().enumerate() {
            *out = self.weighted.column(c).dot(&y) / weights_q[c].sqrt();
        }
        WdlsReport {
            sigma_min,
            damping: lambda2.sqrt(),
        }
    }
}
