//! The `[apf]` section: parameters of the DLS-APF and d-APF controllers (thesis ch. 5–6),
//! with dapf's defaults, docs/equations.md. Every key may change between two controller steps.

use serde::{Deserialize, Serialize};

use crate::schema::{typed, SchemaError, Sections};

/// The `[apf]` keys a running APF applies between two steps: all but the rate and the
/// control points.
pub const LIVE: &[&str] = &[
    "controller",
    "frame_timeout_ms",
    "rho_m",
    "alpha",
    "v_max_m_s",
    "stop_distance_m",
    "influence_dead_band",
    "influence_full",
    "repulsion",
    "pivoting",
    "scene_unknown_speed_scale",
    "singularity",
    "dls",
    "ssm",
];

/// `[apf]` of `sections`, typed and validated for a 6-joint arm: the APF process's own
/// check, and its schema's.
pub fn check(sections: &Sections) -> Result<ApfSection, SchemaError> {
    let section: ApfSection = typed(sections, "apf")?;
    section.validate(6).map_err(|e| SchemaError {
        // "singularity.lower/upper" names two keys: point at the first one.
        key: format!("apf.{}", e.key.split('/').next().unwrap_or(&e.key)),
        reason: e.to_string(),
    })?;
    Ok(section)
}

/// Which controller computes the repulsion and the limits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The dual APF: obstacle and singularity avoidance on the decoupled model (ch. 6).
    #[default]
    Dapf,
    /// The reference DLS-APF: obstacle avoidance with a weighted damped least-squares
    /// inverse of the TCP Jacobian (ch. 5).
    Dls,
}

impl ControllerKind {
    /// Every controller's configuration name (`apf.controller`, `--controller`).
    pub const NAMES: [&'static str; 2] = ["dapf", "dls"];
}

impl std::str::FromStr for ControllerKind {
    type Err = String;

    /// `dapf` or `dls`, as in the configuration.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "dapf" => Ok(Self::Dapf),
            "dls" => Ok(Self::Dls),
            _ => Err(format!(
                "unknown controller {s:?}; expected one of {}",
                Self::NAMES.join(", ")
            )),
        }
    }
}

/// Direction of the singularity repulsion of one joint (eq. 6.10–6.13).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SingularDirection {
    /// Away from the singular set: the direction that lowers d_sing (dapf's default).
    #[default]
    Away,
    /// Against the joint's current velocity (the thesis's wording).
    OpposeVelocity,
}

/// Which robot points repel (eq. 5.10–5.11 repel only the TCP).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RepulsionMode {
    /// The thesis's law: only the TCP repels (eq. 5.10); the links are protected by the
    /// velocity limits alone. What `dapf scenario` uses to reproduce chapter 8.
    Tcp,
    /// Beyond the thesis: the closest control point of every link within ρ repels along
    /// its own distance vector through its own Jacobian, the closest first (task priority),
    /// and the TCP's repulsion and orientation take the remaining freedom.
    #[default]
    WholeBody,
}

/// Speed and separation monitoring after ISO/TS 15066 (beyond the thesis): the speed at
/// which a control point may approach an obstacle shrinks with their surface separation S
/// and the obstacle's measured closing speed v_h, down to zero:
/// `v_allowed = (S − C − v_h·(T_r + T_s)) / (T_r + T_s/2)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SsmSection {
    /// Apply it.
    pub enabled: bool,
    /// T_r, s: the system's reaction time (camera, segmentation, APF and driver latency).
    pub reaction_time_s: f64,
    /// T_s, s: the robot's stopping time (the driver's jerk-limited stop).
    pub stop_time_s: f64,
    /// C, m: the separation that must remain (intrusion distance and measurement
    /// uncertainty together).
    pub intrusion_m: f64,
    /// Time constant, s, with which a measured closing speed decays once it drops (a peak
    /// hold against the frames' noise).
    pub closing_speed_hold_s: f64,
}

impl Default for SsmSection {
    fn default() -> Self {
        Self {
            enabled: true,
            reaction_time_s: 0.1,
            stop_time_s: 0.3,
            intrusion_m: 0.03,
            closing_speed_hold_s: 0.3,
        }
    }
}

/// Control points along the links (thesis Fig. 5.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlPointsSection {
    /// Points per link, base to tip, on each link's axis capsule of the robot body: one at
    /// its far end, or n ≥ 2 spread evenly from end to end (`BodyModel::control_points`).
    pub per_link: Vec<u8>,
    /// Also a control point at the TCP (the one whose region of interest drives the
    /// repulsion, eq. 5.10–5.11).
    pub tcp: bool,
}

impl Default for ControlPointsSection {
    fn default() -> Self {
        Self {
            per_link: vec![0, 5, 5, 1, 1, 1],
            tcp: true,
        }
    }
}

/// The singularity potential of the d-APF (eq. 6.4–6.13).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SingularitySection {
    /// ρ0_s: centre of the risk sigmoid (eq. 6.8).
    pub rho0: f64,
    /// α_s > 0: steepness of the risk sigmoid.
    pub alpha: f64,
    /// l_t: risk is 0 below this singularity distance.
    pub lower: f64,
    /// u_t: risk is 1 above this singularity distance.
    pub upper: f64,
    /// v_sing,max, m/s: largest singularity repulsion at the joint's characteristic length.
    pub v_max_m_s: f64,
    /// Direction of the per-joint repulsion.
    pub direction: SingularDirection,
    /// While avoiding, a factor joint may approach its singular set no faster than its
    /// angular distance from the set over this time, s, so the jerk-limited driver can
    /// still stop short of it (beyond the thesis, whose sigmoid limit starts too late for
    /// a joint already moving fast); 0 disables the cap.
    pub approach_time_s: f64,
}

impl Default for SingularitySection {
    fn default() -> Self {
        // Fig. 6.3's values: continuous at both thresholds.
        Self {
            rho0: 0.944,
            alpha: 100.0,
            lower: 0.890,
            upper: 0.998,
            v_max_m_s: 0.2,
            direction: SingularDirection::Away,
            approach_time_s: 0.5,
        }
    }
}

/// Damping of the DLS-APF's weighted damped least squares (eq. 5.13–5.15).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DlsSection {
    /// ε: smallest singular value below which damping starts.
    pub singular_value_threshold: f64,
    /// λ_max: damping at an exact singularity.
    pub max_damping: f64,
    /// Joint-space weights (one per joint; empty = all 1).
    pub joint_weights: Vec<f64>,
}

impl Default for DlsSection {
    fn default() -> Self {
        Self {
            singular_value_threshold: 0.05,
            max_damping: 0.05,
            joint_weights: Vec::new(),
        }
    }
}

/// All APF parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ApfSection {
    /// Which controller runs.
    pub controller: ControllerKind,
    /// Rate of the apf process, Hz (structural: a change restarts the process).
    pub rate_hz: f64,
    /// An obstacle frame whose camera stamp is older than this, ms, no longer counts: the
    /// scene is unknown and the speed limits shrink (docs/safety.md).
    pub frame_timeout_ms: f64,
    /// ρ, m: distances above it are ignored; the risk sigmoid's reference distance (eq. 5.6).
    pub rho_m: f64,
    /// α: steepness of the obstacle risk and repulsion sigmoids (eq. 5.6, 5.11).
    pub alpha: f64,
    /// v_max, m/s: largest repulsive TCP speed (eq. 5.11).
    pub v_max_m_s: f64,
    /// Stop distance, m, surface to surface: a control point this close to an obstacle has
    /// risk 1, so no joint may move it closer; between it and twice it the risk rises
    /// continuously from eq. 5.6's value to 1 (not in the thesis, whose risk never reaches
    /// 1 and lets the arm creep on; 0 = the thesis's behaviour). Must be below `rho_m / 2`.
    pub stop_distance_m: f64,
    /// Joint influence dead-band (docs/equations.md's reading of eq. 5.7–5.8): a joint whose motion
    /// moves a control point towards the obstacle with a direction cosine
    /// `J_cp,j·d̂/‖J_cp,j‖` at or below this is not limited by that point.
    pub influence_dead_band: f64,
    /// Direction cosine at and above which a joint takes the point's whole risk; between
    /// the dead-band and this the weight rises linearly from 0 to 1.
    pub influence_full: f64,
    /// Which robot points repel.
    pub repulsion: RepulsionMode,
    /// Add Flacco's pivoting term (footnote 16 of ch. 5) to the repulsion.
    pub pivoting: bool,
    /// Gain of the pivoting term, s (multiplies the turn rate of the repulsion direction).
    pub pivot_gain_s: f64,
    /// Safe joint speeds q̇max, rad/s, one per joint; empty = the robot's own limits.
    /// Never above the robot's limits (clamped).
    pub safe_speed_rad_s: Vec<f64>,
    /// Fraction of the safe speeds allowed while the scene is unknown (no fresh frame).
    pub scene_unknown_speed_scale: f64,
    /// Control points.
    pub control_points: ControlPointsSection,
    /// Singularity potential (d-APF).
    pub singularity: SingularitySection,
    /// Speed and separation monitoring.
    pub ssm: SsmSection,
    /// Damped least squares (DLS-APF).
    pub dls: DlsSection,
}

impl Default for ApfSection {
    fn default() -> Self {
        Self {
            controller: ControllerKind::Dapf,
            rate_hz: 500.0,
            frame_timeout_ms: 150.0,
            rho_m: 0.4,
            alpha: 6.0,
            v_max_m_s: 0.6,
            stop_distance_m: 0.0,
            influence_dead_band: 0.05,
            influence_full: 0.25,
            repulsion: RepulsionMode::WholeBody,
            pivoting: false,
            pivot_gain_s: 0.1,
            safe_speed_rad_s: Vec::new(),
            scene_unknown_speed_scale: 0.1,
            control_points: ControlPointsSection::default(),
            singularity: SingularitySection::default(),
            ssm: SsmSection::default(),
            dls: DlsSection::default(),
        }
    }
}

/// An `[apf]` value out of range: names the key, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("apf.{key} = {value}: {allowed}")]
pub struct ApfParamError {
    /// Dotted key below `apf`.
    pub key: String,
    /// The offending value, as text.
    pub value: String,
    /// What would be accepted.
    pub allowed: String,
}

impl ApfSection {
    /// Checks every value against its range. `dof` is the robot's joint count.
    pub fn validate(&self, dof: usize) -> Result<(), ApfParamError> {
        let err = |key: &str, value: String, allowed: &str| ApfParamError {
            key: key.to_string(),
            value,
            allowed: allowed.to_string(),
        };
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(key, v.to_string(), "must be finite and > 0"))
            }
        };
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(err(key, v.to_string(), "must be finite and >= 0"))
            }
        };
        if !(self.rate_hz.is_finite() && (1.0..=2000.0).contains(&self.rate_hz)) {
            return Err(err(
                "rate_hz",
                self.rate_hz.to_string(),
                "must lie in [1, 2000]",
            ));
        }
        positive("frame_timeout_ms", self.frame_timeout_ms)?;
        positive("rho_m", self.rho_m)?;
        positive("alpha", self.alpha)?;
        non_negative("v_max_m_s", self.v_max_m_s)?;
        non_negative("stop_distance_m", self.stop_distance_m)?;
        if self.stop_distance_m * 2.0 >= self.rho_m {
            return Err(err(
                "stop_distance_m",
                self.stop_distance_m.to_string(),
                "must be below rho_m / 2",
            ));
        }
        let (band, full) = (self.influence_dead_band, self.influence_full);
        if !(band.is_finite() && full.is_finite() && 0.0 <= band && band < full && full <= 1.0) {
            return Err(err(
                "influence_dead_band/influence_full",
                format!("{band} / {full}"),
                "need 0 <= influence_dead_band < influence_full <= 1",
            ));
        }
        let ssm = &self.ssm;
        non_negative("ssm.reaction_time_s", ssm.reaction_time_s)?;
        non_negative("ssm.stop_time_s", ssm.stop_time_s)?;
        if ssm.reaction_time_s + ssm.stop_time_s <= 0.0 {
            return Err(err(
                "ssm.reaction_time_s",
                ssm.reaction_time_s.to_string(),
                "ssm.reaction_time_s + ssm.stop_time_s must be > 0",
            ));
        }
        non_negative("ssm.intrusion_m", ssm.intrusion_m)?;
        positive("ssm.closing_speed_hold_s", ssm.closing_speed_hold_s)?;
        non_negative("pivot_gain_s", self.pivot_gain_s)?;
        let s = self.scene_unknown_speed_scale;
        if !(0.0..=1.0).contains(&s) {
            return Err(err(
                "scene_unknown_speed_scale",
                s.to_string(),
                "must lie in [0, 1]",
            ));
        }
        if !self.safe_speed_rad_s.is_empty() {
            if self.safe_speed_rad_s.len() != dof {
                return Err(err(
                    "safe_speed_rad_s",
                    format!("{:?}", self.safe_speed_rad_s),
                    &format!("needs {dof} values (one per joint) or none"),
                ));
            }
            for (i, v) in self.safe_speed_rad_s.iter().enumerate() {
                non_negative(&format!("safe_speed_rad_s[{i}]"), *v)?;
            }
        }
        let cp = &self.control_points;
        if cp.per_link.len() != dof {
            return Err(err(
                "control_points.per_link",
                format!("{:?}", cp.per_link),
                &format!("needs {dof} counts, one per link"),
            ));
        }
        let total: usize =
            cp.per_link.iter().map(|n| usize::from(*n)).sum::<usize>() + usize::from(cp.tcp);
        if total == 0 || total > MAX_CONTROL_POINTS {
            return Err(err(
                "control_points",
                total.to_string(),
                &format!("needs 1 to {MAX_CONTROL_POINTS} control points in all"),
            ));
        }
        let sg = &self.singularity;
        positive("singularity.alpha", sg.alpha)?;
        non_negative("singularity.approach_time_s", sg.approach_time_s)?;
        non_negative("singularity.v_max_m_s", sg.v_max_m_s)?;
        if !(sg.lower.is_finite()
            && sg.upper.is_finite()
            && 0.0 <= sg.lower
            && sg.lower < sg.upper
            && sg.upper <= 1.0)
        {
            return Err(err(
                "singularity.lower/upper",
                format!("{} / {}", sg.lower, sg.upper),
                "need 0 <= lower < upper <= 1",
            ));
        }
        if !(sg.rho0.is_finite() && sg.lower <= sg.rho0 && sg.rho0 <= sg.upper) {
            return Err(err(
                "singularity.rho0",
                sg.rho0.to_string(),
                "must lie between singularity.lower and singularity.upper",
            ));
        }
        positive(
            "dls.singular_value_threshold",
            self.dls.singular_value_threshold,
        )?;
        positive("dls.max_damping", self.dls.max_damping)?;
        if !self.dls.joint_weights.is_empty() {
            if self.dls.joint_weights.len() != dof {
                return Err(err(
                    "dls.joint_weights",
                    format!("{:?}", self.dls.joint_weights),
                    &format!("needs {dof} values or none"),
                ));
            }
            for (i, v) in self.dls.joint_weights.iter().enumerate() {
                positive(&format!("dls.joint_weights[{i}]"), *v)?;
            }
        }
        Ok(())
    }
}

/// Most control points a configuration may ask for.
pub const MAX_CONTROL_POINTS: usize = 32;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_design() {
        let p = ApfSection::default();
        p.validate(6).unwrap();
        assert_eq!((p.rho_m, p.alpha, p.v_max_m_s), (0.4, 6.0, 0.6));
        let s = &p.singularity;
        assert_eq!(
            (s.rho0, s.alpha, s.lower, s.upper),
            (0.944, 100.0, 0.890, 0.998)
        );
        let n: usize = p
            .control_points
            .per_link
            .iter()
            .map(|n| usize::from(*n))
            .sum();
        assert_eq!(n + 1, 14, "13 link points and the TCP by default");
    }

    #[test]
    fn toml_overrides_and_unknown_keys() {
        let p: ApfSection =
            toml::from_str("controller = \"dls\"\nrho_m = 0.5\n[singularity]\nv_max_m_s = 0.1\n")
                .unwrap();
        assert_eq!(p.controller, ControllerKind::Dls);
        assert_eq!(p.rho_m, 0.5);
        assert_eq!(p.singularity.v_max_m_s, 0.1);
        assert_eq!(p.alpha, 6.0);
        let e = toml::from_str::<ApfSection>("rho = 0.5\n").unwrap_err();
        assert!(e.to_string().contains("unknown field `rho`"), "{e}");
    }

    #[test]
    fn out_of_range_values_name_their_key() {
        let cases: Vec<(ApfSection, &str)> = vec![
            (
                ApfSection {
                    rho_m: 0.0,
                    ..Default::default()
                },
                "apf.rho_m = 0",
            ),
            (
                ApfSection {
                    alpha: f64::NAN,
                    ..Default::default()
                },
                "apf.alpha = NaN",
            ),
            (
                ApfSection {
                    scene_unknown_speed_scale: 1.5,
                    ..Default::default()
                },
                "apf.scene_unknown_speed_scale = 1.5",
            ),
            (
                ApfSection {
                    safe_speed_rad_s: vec![1.0; 5],
                    ..Default::default()
                },
                "apf.safe_speed_rad_s",
            ),
            (
                ApfSection {
                    singularity: SingularitySection {
                        lower: 0.99,
                        upper: 0.9,
                        ..Default::default()
                    },
                    ..Default::default()
                },
                "apf.singularity.lower/upper",
            ),
            (
                ApfSection {
                    control_points: ControlPointsSection {
                        per_link: vec![0; 6],
                        tcp: false,
                    },
                    ..Default::default()
                },
                "apf.control_points = 0",
            ),
            (
                ApfSection {
                    dls: DlsSection {
                        joint_weights: vec![1.0, 1.0, 1.0, 1.0, 1.0, -1.0],
                        ..Default::default()
                    },
                    ..Default::default()
                },
                "apf.dls.joint_weights[5] = -1",
            ),
        ];
        for (p, expected) in cases {
            let e = p.validate(6).unwrap_err().to_string();
            assert!(e.starts_with(expected), "{e} vs {expected}");
        }
    }
}
