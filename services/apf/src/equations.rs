//! The scalar potentials of the thesis, one function per equation.

/// Obstacle (collision) risk of a control point at distance `d_m` (eq. 5.6):
/// `1/(1 + exp((d/ρ − 1)·α))`; 0 when nothing is within reach (`d_m` infinite).
#[must_use]
pub fn obstacle_risk(d_m: f64, rho_m: f64, alpha: f64) -> f64 {
    if !d_m.is_finite() {
        return 0.0;
    }
    1.0 / (1.0 + ((d_m / rho_m - 1.0) * alpha).exp())
}

/// Magnitude of the repulsive TCP velocity for the smallest distance `d_min_m`
/// (eq. 5.11, Flacco et al.): `v_max/(1 + exp((2·d/ρ − 1)·α))`; 0 when nothing is within
/// reach. Half of `v_max` at d = ρ/2.
#[must_use]
pub fn repulsion_magnitude(d_min_m: f64, rho_m: f64, alpha: f64, v_max_m_s: f64) -> f64 {
    if !d_min_m.is_finite() {
        return 0.0;
    }
    v_max_m_s / (1.0 + ((d_min_m * 2.0 / rho_m - 1.0) * alpha).exp())
}

/// Singularity proximity risk for a singularity distance `d` ∈ [0, 1] (eq. 6.8):
/// 0 below `lower`, 1 above `upper`, `1/(1 + exp(−α_s·(d − ρ0_s)))` between.
#[must_use]
pub fn singularity_risk(d: f64, rho0: f64, alpha: f64, lower: f64, upper: f64) -> f64 {
    if d < lower {
        0.0
    } else if d > upper {
        1.0
    } else {
        1.0 / (1.0 + (-alpha * (d - rho0)).exp())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_5_6_hand_values() {
        // At d = ρ the risk is 1/2; at d = 0 it is 1/(1 + e^{−α}); far away it vanishes.
        assert!((obstacle_risk(0.4, 0.4, 6.0) - 0.5).abs() < 1e-15);
        assert!((obstacle_risk(0.0, 0.4, 6.0) - 1.0 / (1.0 + (-6.0f64).exp())).abs() < 1e-15);
        assert!((obstacle_risk(0.2, 0.4, 6.0) - 1.0 / (1.0 + (-3.0f64).exp())).abs() < 1e-15);
        assert_eq!(obstacle_risk(f64::INFINITY, 0.4, 6.0), 0.0);
    }

    #[test]
    fn eq_5_11_hand_values() {
        assert!((repulsion_magnitude(0.2, 0.4, 6.0, 0.6) - 0.3).abs() < 1e-15);
        let at_zero = 0.6 / (1.0 + (-6.0f64).exp());
        assert!((repulsion_magnitude(0.0, 0.4, 6.0, 0.6) - at_zero).abs() < 1e-15);
        let at_rho = 0.6 / (1.0 + 6.0f64.exp());
        assert!((repulsion_magnitude(0.4, 0.4, 6.0, 0.6) - at_rho).abs() < 1e-15);
        assert_eq!(repulsion_magnitude(f64::INFINITY, 0.4, 6.0, 0.6), 0.0);
    }

    #[test]
    fn eq_6_8_hand_values_and_continuity() {
        let r = |d| singularity_risk(d, 0.944, 100.0, 0.890, 0.998);
        assert_eq!(r(0.5), 0.0);
        assert_eq!(r(0.999), 1.0);
        assert!((r(0.944) - 0.5).abs() < 1e-15);
        // Fig. 6.3's values make the sigmoid nearly continuous at both thresholds.
        assert!(r(0.890) < 0.005 && r(0.998) > 0.995);
    }
}
