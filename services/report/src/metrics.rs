//! The metrics of one run ([`Metrics`], deterministic) and its step times ([`StepTimes`],
//! wall-clock).

use serde::{Deserialize, Serialize, Serializer};
use thiserror::Error;

use crate::trace::{Mode, Trace, N};

/// A robot point faster than this, m/s, counts as moving (`moving_contacts`).
pub const MOVING_SPEED_M_S: f64 = 0.01;

/// A repulsion that starts after at least this long without one is a new repulsion event,
/// s (a repulsion flickering at the edge of its range is one event).
pub const REPULSION_GAP_S: f64 = 0.5;

/// Significant digits every float of `metrics.json` and `timing.json` is rounded to, so that
/// the text is stable (the same trace gives the same bytes).
pub const SIGNIFICANT_DIGITS: usize = 9;

/// The limits a run is judged against: the `[scenario]` section of a scenario config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Thresholds {
    /// Separation below which the operator counts as too close (time below it is reported), m.
    pub safety_distance_m: f64,
    /// Separation below which a real robot's safety system would stop it, m.
    pub stop_distance_m: f64,
    /// |det J_TCP| below which a real robot would stop for a singularity.
    pub det_j_tcp_min: f64,
    /// A commanded joint speed above `velocity_limit_rad_s[j] · speed_margin` is a speed stop.
    pub speed_margin: f64,
    /// Time a real robot needs to be re-armed after a non-critical (speed or singularity)
    /// stop, s (thesis §8.2: 20 s); added to the task time in `task_time_rearm_s`.
    pub rearm_s: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            safety_distance_m: 0.1,
            stop_distance_m: 0.05,
            det_j_tcp_min: 1e-3,
            speed_margin: 1.0,
            rearm_s: 20.0,
        }
    }
}

/// Why [`Thresholds::validate`] refused a configuration.
#[derive(Clone, Debug, PartialEq, Error)]
#[non_exhaustive]
pub enum ThresholdsError {
    /// A value outside its range.
    #[error("scenario.{key} = {value} outside {range}")]
    OutOfRange {
        /// The key within `[scenario]`.
        key: &'static str,
        /// The configured value.
        value: f64,
        /// The accepted range, as text.
        range: &'static str,
    },
    /// The stop distance lies beyond the safety distance.
    #[error(
        "scenario.stop_distance_m = {stop_distance_m} exceeds scenario.safety_distance_m = \
         {safety_distance_m}: a robot stops inside the safety zone, not before it"
    )]
    StopBeyondSafety {
        /// The configured stop distance, m.
        stop_distance_m: f64,
        /// The configured safety distance, m.
        safety_distance_m: f64,
    },
}

impl Thresholds {
    /// Checks every value; the error names the `scenario.<key>` and its value.
    pub fn validate(&self) -> Result<(), ThresholdsError> {
        let checks: [(&'static str, f64, bool, &'static str); 5] = [
            (
                "safety_distance_m",
                self.safety_distance_m,
                self.safety_distance_m > 0.0,
                "(0, inf)",
            ),
            (
                "stop_distance_m",
                self.stop_distance_m,
                self.stop_distance_m > 0.0,
                "(0, inf)",
            ),
            (
                "det_j_tcp_min",
                self.det_j_tcp_min,
                self.det_j_tcp_min >= 0.0,
                "[0, inf)",
            ),
            (
                "speed_margin",
                self.speed_margin,
                self.speed_margin > 0.0,
                "(0, inf)",
            ),
            ("rearm_s", self.rearm_s, self.rearm_s >= 0.0, "[0, inf)"),
        ];
        for (key, value, ok, range) in checks {
            if !(ok && value.is_finite()) {
                return Err(ThresholdsError::OutOfRange { key, value, range });
            }
        }
        if self.stop_distance_m > self.safety_distance_m {
            return Err(ThresholdsError::StopBeyondSafety {
                stop_distance_m: self.stop_distance_m,
                safety_distance_m: self.safety_distance_m,
            });
        }
        Ok(())
    }
}

/// Protective stops a real robot would have made, counted as events: each entry into the
/// condition (false → true from one sample to the next, or true in the first sample) is one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ProtectiveStops {
    /// Entries into "any cause below holds". A sample with two causes is one event here, so
    /// this is at most the sum of the causes.
    pub events: u64,
    /// Entries into: some commanded `|dq_cmd[j]| > velocity_limit_rad_s[j] · speed_margin`.
    pub speed: u64,
    /// Entries into: `|det J_TCP| < det_j_tcp_min`.
    pub singularity: u64,
    /// Entries into: `separation_m < stop_distance_m`.
    pub proximity: u64,
    /// Entries into "speed or singularity": the non-critical stops, each of which costs a
    /// real robot a re-arm (`rearm_s`).
    pub non_critical: u64,
}

/// What one run achieved. Serialised by [`Metrics::to_json`] in this field order; non-finite
/// values (no obstacle: separation ∞; no samples) become `null`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    /// Smallest ground-truth separation between the robot body and the obstacle, m
    /// (∞ without an obstacle).
    #[serde(serialize_with = "ser_f64")]
    pub min_separation_m: f64,
    /// Smallest ground-truth separation between the robot's tool (at the TCP) and the
    /// obstacle, m (∞ without an obstacle).
    #[serde(serialize_with = "ser_f64")]
    pub min_tcp_separation_m: f64,
    /// Time with `separation_m < safety_distance_m`: samples below × driver period, s.
    #[serde(serialize_with = "ser_f64")]
    pub time_below_safety_s: f64,
    /// Contact events while moving: entries into "`separation_m` ≤ 0 and some robot point
    /// faster than [`MOVING_SPEED_M_S`]".
    pub moving_contacts: u64,
    /// Samples in which some joint position lies outside `[q_min, q_max]`.
    pub joint_limit_violations: u64,
    /// Smallest |det J_TCP| over the run.
    #[serde(serialize_with = "ser_f64")]
    pub min_abs_det_j_tcp: f64,
    /// Smallest |f(q3)| (elbow factor, eq. 7.13) over the run.
    #[serde(serialize_with = "ser_f64")]
    pub min_abs_f_q3: f64,
    /// Smallest |h(q2, q3)| (shoulder factor, eq. 7.13) over the run, m.
    #[serde(serialize_with = "ser_f64")]
    pub min_abs_h_q2q3: f64,
    /// Smallest |g(q5)| (wrist factor, eq. 7.14) over the run.
    #[serde(serialize_with = "ser_f64")]
    pub min_abs_g_q5: f64,
    /// Protective-stop events, with their causes.
    pub protective_stops: ProtectiveStops,
    /// Largest `|dq_cmd[j]| / velocity_limit_rad_s[j]` over joints and samples (0 without
    /// samples).
    #[serde(serialize_with = "ser_f64")]
    pub max_speed_ratio: f64,
    /// Largest `|dq_cmd[j]| / planned_speed_rad_s[j]` over joints and the samples without
    /// repulsion: how much faster than planned the arm is driven by the task itself, e.g.
    /// catching up after being held back (issue 18; ≤ 1.05 is no sprint). A joint that the
    /// repulsion drove beyond its planned speed counts as repelled until it is back within
    /// it and no longer speeding up from it (the repulsion's momentum is the repulsion's).
    /// 0 without such samples.
    #[serde(serialize_with = "ser_f64")]
    pub max_speed_ratio_task: f64,
    /// Largest `|dq_cmd[j]| / planned_speed_rad_s[j]` over joints and the samples with
    /// repulsion (and the brakes from it, see `max_speed_ratio_task`): the speed the
    /// repulsion itself demands, reported apart (issue 18). 0 without such samples.
    #[serde(serialize_with = "ser_f64")]
    pub max_speed_ratio_repulsion: f64,
    /// How far beyond its planned speed the arm comes back after being held back:
    /// max(0, `|dq_cmd[j]| / planned_speed_rad_s[j]` − 1) over joints and the samples
    /// without repulsion that follow a hold-back (a repulsion, an unknown scene, or the
    /// driver not tracking). Issue 18 asks for ≤ 0.05. 0 without a hold-back.
    #[serde(serialize_with = "ser_f64")]
    pub resume_overshoot: f64,
    /// Repulsion events: entries into repulsion (some `dq_rep` ≠ 0) after at least
    /// [`REPULSION_GAP_S`] without one.
    pub repulsion_events: u64,
    /// Task time lost per repulsion event, s: the sum of `dt · (1 − time_scale /
    /// timeline_rate)` over the samples from the first event on (each event's share runs
    /// to the next one; once back on its path the timeline loses nothing), over the
    /// events. `None` (null) without an event.
    #[serde(serialize_with = "ser_opt_f64")]
    pub time_lost_per_repulsion_s: Option<f64>,
    /// Mean duration of a completed task loop, s: (time of the last `loop_index` increment −
    /// time of the first sample) / loops completed; `None` (null) when no loop completed.
    #[serde(serialize_with = "ser_opt_f64")]
    pub task_time_s: Option<f64>,
    /// `task_time_s` plus `rearm_s` for every non-critical stop, spread over the completed
    /// loops: the loop time a real robot would need (thesis §8.2). `None` with no loop.
    #[serde(serialize_with = "ser_opt_f64")]
    pub task_time_rearm_s: Option<f64>,
    /// Task loops completed: the sum of the `loop_index` increments.
    pub loops_completed: u64,
    /// Largest distance of the TCP from the reference TCP (`|tcp − tcp_ref|`), m.
    #[serde(serialize_with = "ser_f64")]
    pub tcp_max_displacement_m: f64,
    /// Per joint, the time the APF blocked one of its directions (its speed limit on that
    /// side 0, eq. 5.7–5.8: a control point at the stop distance or in the dark of an
    /// occlusion), s.
    #[serde(serialize_with = "ser_f64_array")]
    pub blocked_s: [f64; N],
    /// `|tcp − tcp_ref|` in the last sample, m (`NaN`, serialised null, without samples).
    #[serde(serialize_with = "ser_f64")]
    pub final_tcp_error_m: f64,
    /// Mean |q_ref − q| per joint, rad.
    #[serde(serialize_with = "ser_f64_array")]
    pub tracking_error_mean_rad: [f64; N],
    /// Largest |q_ref − q| per joint, rad.
    #[serde(serialize_with = "ser_f64_array")]
    pub tracking_error_max_rad: [f64; N],
    /// Samples × driver period, s.
    #[serde(serialize_with = "ser_f64")]
    pub duration_s: f64,
}

/// Rising-edge counter of one condition.
#[derive(Default)]
struct Edges {
    active: bool,
    count: u64,
}

impl Edges {
    fn update(&mut self, now: bool) {
        if now && !self.active {
            self.count += 1;
        }
        self.active = now;
    }
}

impl Metrics {
    /// Computes the metrics of `trace` against `thresholds` (validated or not: the comparisons
    /// are taken as written). The driver period is `1 / trace.meta.rate_hz`.
    pub fn from_trace(trace: &Trace, thresholds: &Thresholds) -> Self {
        let meta = &trace.meta;
        let period_s = 1.0 / meta.rate_hz;
        let mut min_separation_m = f64::INFINITY;
        let mut min_tcp_separation_m = f64::INFINITY;
        let mut below_safety = 0u64;
        let mut contact = Edges::default();
        let mut max_speed_ratio = 0.0f64;
        let mut max_speed_ratio_task = 0.0f64;
        let mut max_speed_ratio_repulsion = 0.0f64;
        let mut resume_ratio = 0.0f64;
        let mut held_back = false;
        let mut repulsion_events = 0u64;
        let mut last_repulsion_t_s = f64::NEG_INFINITY;
        let mut time_lost_s = 0.0f64;
        let (mut tail, mut rising, mut last_speed) = ([false; N], [false; N], [0.0; N]);
        let mut tcp_max_displacement_m = 0.0f64;
        let mut blocked = [0_u64; N];
        let mut final_tcp_error_m = f64::NAN;
        let mut joint_limit_violations = 0u64;
        let mut min_abs = [f64::INFINITY; 4];
        let (mut any, mut speed, mut singularity, mut proximity, mut non_critical) = (
            Edges::default(),
            Edges::default(),
            Edges::default(),
            Edges::default(),
            Edges::default(),
        );
        let mut err_sum = [0.0; N];
        let mut err_max = [f64::NEG_INFINITY; N];
        let mut loops_completed = 0u64;
        let mut last_increment_t_s = None;
        let first = trace.samples.first();
        let mut loop_index = first.map_or(0, |s| s.loop_index);

        for s in &trace.samples {
            min_separation_m = min_separation_m.min(s.separation_m);
            min_tcp_separation_m = min_tcp_separation_m.min(s.tcp_separation_m);
            contact.update(s.separation_m <= 0.0 && s.max_point_speed_m_s > MOVING_SPEED_M_S);
            let displacement = (0..3)
                .map(|i| (s.tcp[i] - s.tcp_ref[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            tcp_max_displacement_m = tcp_max_displacement_m.max(displacement);
            final_tcp_error_m = displacement;
            let repelled = s.dq_rep.iter().any(|v| *v != 0.0);
            if repelled {
                if s.t_s - last_repulsion_t_s >= REPULSION_GAP_S {
                    repulsion_events += 1;
                }
                last_repulsion_t_s = s.t_s;
            }
            if repulsion_events > 0 {
                time_lost_s += period_s * (1.0 - s.time_scale / meta.timeline_rate);
            }
            held_back |= repelled || s.scene_unknown || s.mode != Mode::Tracking;
            for j in 0..N {
                max_speed_ratio =
                    max_speed_ratio.max(s.dq_cmd[j].abs() / meta.velocity_limit_rad_s[j]);
                let planned = s.dq_cmd[j].abs() / meta.planned_speed_rad_s[j];
                // Once the repulsion lets go, a joint still carries what it built up: an
                // acceleration runs out (the speed rising on for up to a/J) and a speed
                // beyond the plan is braked. That tail is the repulsion's: it lasts while the
                // speed rises on without a pause since it rose under the repulsion, or falls
                // but still lies beyond the plan.
                let speed = s.dq_cmd[j].abs();
                if repelled {
                    (tail[j], rising[j]) = (true, speed > last_speed[j]);
                } else if tail[j] {
                    if speed > last_speed[j] {
                        tail[j] = rising[j];
                    } else {
                        rising[j] = false;
                        tail[j] = planned > 1.0;
                    }
                }
                last_speed[j] = speed;
                if tail[j] {
                    max_speed_ratio_repulsion = max_speed_ratio_repulsion.max(planned);
                } else {
                    max_speed_ratio_task = max_speed_ratio_task.max(planned);
                    if held_back {
                        resume_ratio = resume_ratio.max(planned);
                    }
                }
            }
            if s.separation_m < thresholds.safety_distance_m {
                below_safety += 1;
            }
            for (b, (lo, hi)) in blocked.iter_mut().zip(s.dq_min.iter().zip(&s.dq_max)) {
                *b += u64::from(*lo >= 0.0 || *hi <= 0.0);
            }
            if (0..N).any(|j| !(meta.q_min[j]..=meta.q_max[j]).contains(&s.q[j])) {
                joint_limit_violations += 1;
            }
            for (m, v) in min_abs
                .iter_mut()
                .zip([s.det_j_tcp, s.f_q3, s.h_q2q3, s.g_q5])
            {
                *m = m.min(v.abs());
            }

            let too_fast = (0..N).any(|j| {
                s.dq_cmd[j].abs() > meta.velocity_limit_rad_s[j] * thresholds.speed_margin
            });
            let singular = s.det_j_tcp.abs() < thresholds.det_j_tcp_min;
            let too_close = s.separation_m < thresholds.stop_distance_m;
            speed.update(too_fast);
            singularity.update(singular);
            proximity.update(too_close);
            non_critical.update(too_fast || singular);
            any.update(too_fast || singular || too_close);

            for j in 0..N {
                let e = (s.q_ref[j] - s.q[j]).abs();
                err_sum[j] += e;
                err_max[j] = err_max[j].max(e);
            }

            if s.loop_index > loop_index {
                loops_completed += s.loop_index - loop_index;
                last_increment_t_s = Some(s.t_s);
            }
            loop_index = s.loop_index;
        }

        let n = trace.samples.len() as f64;
        let task_time_s = match (first, last_increment_t_s) {
            (Some(first), Some(t)) => Some((t - first.t_s) / loops_completed as f64),
            _ => None,
        };
        let task_time_rearm_s = task_time_s
            .map(|t| t + thresholds.rearm_s * non_critical.count as f64 / loops_completed as f64);
        Self {
            min_separation_m,
            min_tcp_separation_m,
            time_below_safety_s: below_safety as f64 * period_s,
            moving_contacts: contact.count,
            joint_limit_violations,
            min_abs_det_j_tcp: min_abs[0],
            min_abs_f_q3: min_abs[1],
            min_abs_h_q2q3: min_abs[2],
            min_abs_g_q5: min_abs[3],
            protective_stops: ProtectiveStops {
                events: any.count,
                speed: speed.count,
                singularity: singularity.count,
                proximity: proximity.count,
                non_critical: non_critical.count,
            },
            max_speed_ratio,
            max_speed_ratio_task,
            max_speed_ratio_repulsion,
            resume_overshoot: (resume_ratio - 1.0).max(0.0),
            repulsion_events,
            time_lost_per_repulsion_s: (repulsion_events > 0)
                .then(|| time_lost_s / repulsion_events as f64),
            task_time_s,
            task_time_rearm_s,
            loops_completed,
            tcp_max_displacement_m,
            blocked_s: blocked.map(|b| b as f64 * period_s),
            final_tcp_error_m,
            tracking_error_mean_rad: err_sum.map(|s| s / n),
            tracking_error_max_rad: err_max,
            duration_s: n * period_s,
        }
    }

    /// `metrics.json`: pretty JSON in field order, floats rounded to [`SIGNIFICANT_DIGITS`],
    /// non-finite as `null`, with a final newline. Identical metrics give identical bytes.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self).map(|s| s + "\n")
    }
}

/// Summary of one stage's wall-clock step times, µs (all `NaN`, serialised `null`, without
/// samples).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepStats {
    /// Steps timed.
    pub count: u64,
    /// Mean, µs.
    #[serde(serialize_with = "ser_f64")]
    pub mean_us: f64,
    /// Median (mean of the two middle values for an even count), µs.
    #[serde(serialize_with = "ser_f64")]
    pub median_us: f64,
    /// 99th percentile (nearest rank: the ⌈0.99·count⌉-th smallest), µs.
    #[serde(serialize_with = "ser_f64")]
    pub p99_us: f64,
    /// Smallest, µs.
    #[serde(serialize_with = "ser_f64")]
    pub min_us: f64,
    /// Largest, µs.
    #[serde(serialize_with = "ser_f64")]
    pub max_us: f64,
    /// Population standard deviation, µs.
    #[serde(serialize_with = "ser_f64")]
    pub std_us: f64,
}

impl StepStats {
    /// Statistics of step times given in ns.
    pub fn from_ns(step_ns: &[u64]) -> Self {
        let mut sorted = step_ns.to_vec();
        sorted.sort_unstable();
        let us = |ns: u64| ns as f64 * 1e-3;
        let n = sorted.len();
        if n == 0 {
            return Self {
                count: 0,
                mean_us: f64::NAN,
                median_us: f64::NAN,
                p99_us: f64::NAN,
                min_us: f64::NAN,
                max_us: f64::NAN,
                std_us: f64::NAN,
            };
        }
        let mean_us = sorted.iter().map(|&v| us(v)).sum::<f64>() / n as f64;
        let var = sorted
            .iter()
            .map(|&v| (us(v) - mean_us).powi(2))
            .sum::<f64>()
            / n as f64;
        let median_us = if n % 2 == 1 {
            us(sorted[n / 2])
        } else {
            0.5 * (us(sorted[n / 2 - 1]) + us(sorted[n / 2]))
        };
        // Nearest rank, in integers: ⌈99·n/100⌉ ≥ 1.
        let rank = (99 * n).div_ceil(100);
        Self {
            count: n as u64,
            mean_us,
            median_us,
            p99_us: us(sorted[rank - 1]),
            min_us: us(sorted[0]),
            max_us: us(sorted[n - 1]),
            std_us: var.sqrt(),
        }
    }
}

/// Wall-clock step times of a run (`timing.json`): never deterministic.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepTimes {
    /// The APF stage (the thesis's "component").
    pub apf: StepStats,
    /// The driver core (the thesis's "controller").
    pub driver: StepStats,
}

impl StepTimes {
    /// From `trace.apf_step_ns` and `trace.driver_step_ns`.
    pub fn from_trace(trace: &Trace) -> Self {
        Self {
            apf: StepStats::from_ns(&trace.apf_step_ns),
            driver: StepStats::from_ns(&trace.driver_step_ns),
        }
    }

    /// `timing.json`: pretty JSON like [`Metrics::to_json`].
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self).map(|s| s + "\n")
    }
}

/// `x` rounded to [`SIGNIFICANT_DIGITS`]; `None` when not finite. −0 becomes 0.
pub(crate) fn round_sig(x: f64) -> Option<f64> {
    if !x.is_finite() {
        return None;
    }
    if x == 0.0 {
        return Some(0.0);
    }
    let text = format!("{:.*e}", SIGNIFICANT_DIGITS - 1, x);
    Some(text.parse().unwrap_or(x))
}

fn ser_f64<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    match round_sig(*x) {
        Some(v) => s.serialize_f64(v),
        None => s.serialize_none(),
    }
}

fn ser_opt_f64<S: Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match x.and_then(round_sig) {
        Some(v) => s.serialize_f64(v),
        None => s.serialize_none(),
    }
}

fn ser_f64_array<S: Serializer>(x: &[f64; N], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(x.iter().map(|&v| round_sig(v)))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::trace::{RunMeta, Sample};

    /// A 100 Hz trace of `n` samples at rest at q = 0, well inside every limit.
    pub(crate) fn trace(n: usize) -> Trace {
        let sample = Sample {
            t_s: 0.0,
            q: [0.0; N],
            dq: [0.0; N],
            q_ref: [0.0; N],
            dq_cmd: [0.0; N],
            dq_rep: [0.0; N],
            dq_min: [-1.0; N],
            dq_max: [1.0; N],
            tcp: [0.5, 0.2, 0.4],
            tcp_ref: [0.5, 0.2, 0.4],
            obstacle: None,
            separation_m: f64::INFINITY,
            tcp_separation_m: f64::INFINITY,
            max_point_speed_m_s: 0.0,
            det_j_tcp: 0.5,
            f_q3: 0.8,
            h_q2q3: 0.3,
            g_q5: 0.9,
            f_act: 0.0,
            repelling: false,
            scene_unknown: false,
            mode: Mode::Tracking,
            time_scale: 1.0,
            loop_index: 0,
            waypoint: 0,
        };
        Trace {
            meta: RunMeta {
                scenario: "test/variant".into(),
                controller: "dapf".into(),
                seed: 7,
                rate_hz: 100.0,
                q_min: [-6.0; N],
                q_max: [6.0; N],
                velocity_limit_rad_s: [2.0, 2.0, 3.0, 3.0, 3.0, 3.0],
                planned_speed_rad_s: [1.0, 1.0, 1.5, 1.5, 1.5, 1.5],
                timeline_rate: 1.0,
                purpose: "what the test scene tests".into(),
            },
            samples: (0..n)
                .map(|k| {
                    let mut s = sample;
                    s.t_s = 1.0 + k as f64 * 0.01;
                    s
                })
                .collect(),
            apf_step_ns: vec![],
            driver_step_ns: vec![],
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * (1.0 + b.abs())
    }

    #[test]
    fn separation_minimum_and_time_below_safety() {
        let mut t = trace(50);
        // An obstacle approaches to 0.055 m at sample 30 and leaves again.
        for (k, s) in t.samples.iter_mut().enumerate() {
            s.separation_m = 0.055 + 0.01 * (k as f64 - 30.0).abs();
            s.obstacle = Some([0.8, 0.0, 0.4]);
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert!(close(m.min_separation_m, 0.055), "{}", m.min_separation_m);
        // Below 0.1 m: |k − 30| ≤ 4 → k = 26..=34, 9 samples of 10 ms.
        assert!(
            close(m.time_below_safety_s, 0.09),
            "{}",
            m.time_below_safety_s
        );
        assert!(close(m.duration_s, 0.5));
        // 0.055 m is above the 0.05 m stop distance: no proximity stop.
        assert_eq!(m.protective_stops, ProtectiveStops::default());
    }

    #[test]
    fn protective_stops_count_one_event_per_entry() {
        let mut t = trace(40);
        for (k, s) in t.samples.iter_mut().enumerate() {
            // Proximity: two separate entries (k 5..8 and 20..22).
            if (5..8).contains(&k) || (20..22).contains(&k) {
                s.separation_m = 0.02;
            }
            // Speed: joint 2 limit is 3 rad/s; k 6..10 overlap the first proximity entry.
            if (6..10).contains(&k) {
                s.dq_cmd[2] = -3.5;
            }
            // Singularity: from the first sample on (an entry too), and once more at k 30.
            if k < 2 || k == 30 {
                s.det_j_tcp = -1e-4;
            }
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert_eq!(
            m.protective_stops,
            ProtectiveStops {
                // Union intervals: 0..2, 5..10, 20..22, 30.
                events: 4,
                speed: 1,
                singularity: 2,
                proximity: 2,
                // Speed or singularity: 0..2, 6..10, 30.
                non_critical: 3,
            }
        );
        assert!(close(m.min_abs_det_j_tcp, 1e-4));
        // A speed margin of 1.2 tolerates 3.5 < 3·1.2.
        let lenient = Thresholds {
            speed_margin: 1.2,
            ..Thresholds::default()
        };
        let m = Metrics::from_trace(&t, &lenient);
        assert_eq!(m.protective_stops.speed, 0);
        assert_eq!(m.protective_stops.events, 4);
        assert_eq!(m.protective_stops.non_critical, 2);
    }

    #[test]
    fn tcp_separation_and_moving_contacts() {
        let mut t = trace(20);
        for (k, s) in t.samples.iter_mut().enumerate() {
            s.obstacle = Some([0.8, 0.0, 0.4]);
            // The arm touches the obstacle at k 3..6 (moving), 9..11 (at rest: 0.005 m/s)
            // and 14..16 (moving again, 0.02 m/s), penetrating by 1 cm at k 4.
            s.separation_m = match k {
                3 | 5 | 9 | 10 | 14 | 15 => 0.0,
                4 => -0.01,
                _ => 0.2,
            };
            s.max_point_speed_m_s = match k {
                9 | 10 => 0.005,
                14 | 15 => 0.02,
                _ => 0.3,
            };
            s.tcp_separation_m = 0.25 + 0.01 * (k as f64 - 12.0).abs();
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert_eq!(m.moving_contacts, 2);
        assert!(close(m.min_separation_m, -0.01));
        assert!(
            close(m.min_tcp_separation_m, 0.25),
            "{}",
            m.min_tcp_separation_m
        );
        // Exactly 0.01 m/s is not moving.
        t.samples[14].max_point_speed_m_s = MOVING_SPEED_M_S;
        assert_eq!(
            Metrics::from_trace(&t, &Thresholds::default()).moving_contacts,
            2
        );
        t.samples[15].max_point_speed_m_s = MOVING_SPEED_M_S;
        assert_eq!(
            Metrics::from_trace(&t, &Thresholds::default()).moving_contacts,
            1
        );
    }

    #[test]
    fn tcp_displacement_and_final_error() {
        let mut t = trace(10);
        for (k, s) in t.samples.iter_mut().enumerate() {
            // Pushed 0.03·k along x and 0.04·k along z up to k 5 (|d| = 0.05·k), then back
            // to 0.003, 0.004 off at the end (|d| = 0.005).
            let a = if k <= 5 { k as f64 } else { 0.1 };
            s.tcp = [0.5 + 0.03 * a, 0.2, 0.4 - 0.04 * a];
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert!(
            close(m.tcp_max_displacement_m, 0.25),
            "{}",
            m.tcp_max_displacement_m
        );
        assert!(close(m.final_tcp_error_m, 0.005), "{}", m.final_tcp_error_m);
        let empty = Metrics::from_trace(&trace(0), &Thresholds::default());
        assert!(empty.final_tcp_error_m.is_nan());
        assert_eq!(empty.tcp_max_displacement_m, 0.0);
    }

    #[test]
    fn speed_ratio_is_the_largest_over_joints_and_samples() {
        let mut t = trace(5);
        t.samples[1].dq_cmd[0] = -1.5; // 1.5 / 2 = 0.75
        t.samples[3].dq_cmd[4] = 2.7; // 2.7 / 3 = 0.9
        t.samples[4].dq_cmd[1] = 1.7; // 0.85
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert!(close(m.max_speed_ratio, 0.9), "{}", m.max_speed_ratio);
        assert_eq!(m.protective_stops.speed, 0);
        t.samples[2].dq_cmd[1] = -2.1; // 1.05: over the limit, one speed stop
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert!(close(m.max_speed_ratio, 1.05));
        assert_eq!(m.protective_stops.speed, 1);
    }

    #[test]
    fn task_speed_ratio_is_against_the_planned_speed_outside_repulsion() {
        let mut t = trace(5);
        t.samples[1].dq_cmd[0] = -0.9; // 0.9 / 1.0 planned
        t.samples[3].dq_cmd[4] = 1.8; // 1.8 / 1.5 = 1.2, but repelled: not the task's
        t.samples[3].dq_rep[4] = 0.6;
        t.samples[4].dq_cmd[2] = 1.65; // 1.1
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert!(
            close(m.max_speed_ratio_task, 1.1),
            "{}",
            m.max_speed_ratio_task
        );
        assert!(close(m.max_speed_ratio, 0.6), "{}", m.max_speed_ratio);
    }

    #[test]
    fn resume_overshoot_repulsion_share_and_time_lost_per_event() {
        // 100 Hz, t = 1.00 … 4.99 s. Repulsion in k 50..60 and k 70..80 (one event: the gap
        // is 0.1 s < REPULSION_GAP_S) and k 200..210 (a second event).
        let mut t = trace(400);
        for (k, s) in t.samples.iter_mut().enumerate() {
            if (50..60).contains(&k) || (70..80).contains(&k) || (200..210).contains(&k) {
                s.dq_rep[1] = 0.4;
                s.dq_cmd[1] = 1.6; // 1.6 planned: the repulsion's share
                s.time_scale = 0.0;
            }
            // Before any hold-back: 1.08 × planned, the task's own, not a resume.
            if k == 10 {
                s.dq_cmd[0] = 1.08;
            }
            // After the first event: back at 1.03 × planned, on joint 3 (planned 1.5).
            if k == 100 {
                s.dq_cmd[3] = -1.545;
            }
            // Catching up: the timeline at half rate for 0.2 s after the second event.
            if (210..230).contains(&k) {
                s.time_scale = 0.5;
            }
            // Joint 1 brakes from the repulsion's 1.6 over 3 samples (the repulsion's tail),
            // then comes back to 1.02 × planned once within its plan (k 214, the task's).
            // Joint 2 (planned 1.5) still speeds up from 1.4 to 1.65 after the repulsion
            // (k 210..212, its momentum, the repulsion's), then falls within its plan.
            match k {
                209 => s.dq_cmd[2] = 1.4,
                210 => (s.dq_cmd[1], s.dq_cmd[2]) = (1.4, 1.6),
                211 => (s.dq_cmd[1], s.dq_cmd[2]) = (1.2, 1.65),
                212 => (s.dq_cmd[1], s.dq_cmd[2]) = (1.01, 1.55),
                213 => (s.dq_cmd[1], s.dq_cmd[2]) = (0.9, 1.4),
                214 => s.dq_cmd[1] = 1.02,
                _ => {}
            }
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert!(close(m.max_speed_ratio_repulsion, 1.6));
        assert!(close(m.max_speed_ratio_task, 1.08));
        assert!(close(m.resume_overshoot, 0.03), "{}", m.resume_overshoot);
        // The tail (k 210..213, up to 1.4) is the repulsion's; a sprint once the joint was
        // back within its plan is the task's.
        t.samples[214].dq_cmd[1] = 1.3;
        let sprint = Metrics::from_trace(&t, &Thresholds::default());
        assert!(
            close(sprint.resume_overshoot, 0.3),
            "{}",
            sprint.resume_overshoot
        );
        t.samples[214].dq_cmd[1] = 1.02;
        assert_eq!(m.repulsion_events, 2);
        // Lost: 30 samples at rate 0 (0.30 s) + 20 at half rate (0.10 s), over 2 events.
        let lost = m.time_lost_per_repulsion_s.unwrap();
        assert!(close(lost, 0.2), "{lost}");
        // No repulsion, no hold-back: nothing to report.
        let quiet = Metrics::from_trace(&trace(50), &Thresholds::default());
        assert_eq!(quiet.repulsion_events, 0);
        assert_eq!(quiet.time_lost_per_repulsion_s, None);
        assert_eq!(quiet.resume_overshoot, 0.0);
        assert!(quiet
            .to_json()
            .unwrap()
            .contains("\"time_lost_per_repulsion_s\": null"));
    }

    #[test]
    fn rearm_time_is_added_per_non_critical_stop() {
        let mut t = trace(500); // t = 1.00 … 5.99 s
        for (k, s) in t.samples.iter_mut().enumerate() {
            s.loop_index = k as u64 / 120;
            // Two singular entries (k 10..12, 200) and one overspeed overlapping the second.
            if (10..12).contains(&k) || k == 200 {
                s.det_j_tcp = 1e-4;
            }
            if (200..203).contains(&k) {
                s.dq_cmd[0] = 2.5;
            }
            // A proximity stop is critical: no re-arm.
            if k == 300 {
                s.separation_m = 0.01;
            }
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert_eq!(m.protective_stops.non_critical, 2);
        assert_eq!(m.protective_stops.events, 3);
        // Four loops of 1.2 s, plus 2 · 20 s of re-arm over four loops.
        assert!(close(m.task_time_s.unwrap(), 1.2));
        assert!(
            close(m.task_time_rearm_s.unwrap(), 11.2),
            "{:?}",
            m.task_time_rearm_s
        );
        let quick = Thresholds {
            rearm_s: 2.0,
            ..Thresholds::default()
        };
        let m = Metrics::from_trace(&t, &quick);
        assert!(close(m.task_time_rearm_s.unwrap(), 2.2));
        assert_eq!(
            Metrics::from_trace(&trace(50), &quick).task_time_rearm_s,
            None
        );
    }

    #[test]
    fn tracking_error_mean_and_max_per_joint() {
        let mut t = trace(4);
        for (k, s) in t.samples.iter_mut().enumerate() {
            s.q_ref[1] = 0.1 * k as f64; // errors 0, 0.1, 0.2, 0.3
            s.q[4] = 0.25;
            s.q_ref[4] = if k == 2 { -0.25 } else { 0.25 }; // errors 0, 0, 0.5, 0
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert!(close(m.tracking_error_mean_rad[1], 0.15));
        assert!(close(m.tracking_error_max_rad[1], 0.3));
        assert!(close(m.tracking_error_mean_rad[4], 0.125));
        assert!(close(m.tracking_error_max_rad[4], 0.5));
        for j in [0, 2, 3, 5] {
            assert_eq!(m.tracking_error_mean_rad[j], 0.0);
            assert_eq!(m.tracking_error_max_rad[j], 0.0);
        }
    }

    #[test]
    fn joint_limit_violations_count_samples() {
        let mut t = trace(10);
        t.samples[2].q[0] = 6.1; // above q_max
        t.samples[3].q[5] = -6.5; // below q_min
        t.samples[3].q[1] = 7.0; // same sample: still one
        t.samples[4].q[3] = 6.0; // on the limit: allowed
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert_eq!(m.joint_limit_violations, 2);
    }

    #[test]
    fn task_time_from_loop_increments() {
        let mut t = trace(500); // t = 1.00 … 5.99 s
        for s in &mut t.samples {
            let k = ((s.t_s - 1.0) * 100.0).round() as u64;
            s.loop_index = k / 120;
        }
        let m = Metrics::from_trace(&t, &Thresholds::default());
        // Increments at k = 120, 240, 360, 480: four loops of 1.2 s each.
        assert_eq!(m.loops_completed, 4);
        assert!(close(m.task_time_s.unwrap(), 1.2), "{:?}", m.task_time_s);

        let none = Metrics::from_trace(&trace(50), &Thresholds::default());
        assert_eq!(none.loops_completed, 0);
        assert_eq!(none.task_time_s, None);
        assert!(none.to_json().unwrap().contains("\"task_time_s\": null"));
    }

    #[test]
    fn same_trace_same_bytes() {
        let mut t = trace(300);
        for (k, s) in t.samples.iter_mut().enumerate() {
            let x = k as f64 * 0.01;
            s.q[0] = x.sin() / 3.0;
            s.q_ref[0] = (x + 0.05).sin() / 3.0;
            s.separation_m = 0.2 + 0.1 * (x * 1.7).cos();
            s.det_j_tcp = 0.1 * (x * 0.7).cos();
            s.loop_index = k as u64 / 70;
        }
        let th = Thresholds::default();
        let a = Metrics::from_trace(&t, &th).to_json().unwrap();
        let b = Metrics::from_trace(&t.clone(), &th).to_json().unwrap();
        assert_eq!(a, b);
        // Fixed field order.
        let keys: Vec<usize> = [
            "min_separation_m",
            "time_below_safety_s",
            "joint_limit_violations",
            "min_abs_det_j_tcp",
            "protective_stops",
            "task_time_s",
            "tracking_error_max_rad",
            "duration_s",
        ]
        .iter()
        .map(|k| a.find(&format!("\"{k}\"")).unwrap())
        .collect();
        assert!(keys.windows(2).all(|w| w[0] < w[1]), "{a}");
    }

    #[test]
    fn floats_are_rounded_to_nine_significant_digits() {
        assert_eq!(round_sig(0.1 + 0.2), Some(0.3));
        assert_eq!(round_sig(1.0 / 3.0), Some(0.333333333));
        assert_eq!(round_sig(-123456.789012), Some(-123456.789));
        assert_eq!(round_sig(-0.0).map(f64::to_bits), Some(0.0f64.to_bits()));
        assert_eq!(round_sig(f64::NAN), None);
    }

    #[test]
    fn non_finite_values_serialise_as_null() {
        // No obstacle: separation ∞ → null.
        let mut t = trace(10);
        t.samples[3].q[2] = f64::NAN;
        t.samples[3].q_ref[2] = 0.0;
        let m = Metrics::from_trace(&t, &Thresholds::default());
        assert_eq!(m.min_separation_m, f64::INFINITY);
        let json = m.to_json().unwrap();
        assert!(json.contains("\"min_separation_m\": null"), "{json}");
        // A NaN joint position is a limit violation (outside every range).
        assert_eq!(m.joint_limit_violations, 1);
        // An empty trace: mean of nothing is NaN → null.
        let empty = Metrics::from_trace(&trace(0), &Thresholds::default());
        let v: serde_json::Value = serde_json::from_str(&empty.to_json().unwrap()).unwrap();
        assert!(v["min_abs_det_j_tcp"].is_null());
        assert!(v["tracking_error_mean_rad"][0].is_null());
        assert!(v["tracking_error_max_rad"][5].is_null());
        assert_eq!(v["duration_s"], 0.0);
        let timing = StepTimes::from_trace(&trace(0)).to_json().unwrap();
        let v: serde_json::Value = serde_json::from_str(&timing).unwrap();
        assert_eq!(v["apf"]["count"], 0);
        assert!(v["apf"]["mean_us"].is_null());
    }

    #[test]
    fn step_statistics() {
        // 1..=100 µs.
        let ns: Vec<u64> = (1..=100).rev().map(|k| k * 1000).collect();
        let s = StepStats::from_ns(&ns);
        assert_eq!(s.count, 100);
        assert!(close(s.mean_us, 50.5));
        assert!(close(s.median_us, 50.5));
        assert!(close(s.p99_us, 99.0));
        assert!(close(s.min_us, 1.0));
        assert!(close(s.max_us, 100.0));
        // Population std of 1..=100: sqrt((100² − 1)/12).
        assert!(close(s.std_us, ((100.0f64 * 100.0 - 1.0) / 12.0).sqrt()));
        let odd = StepStats::from_ns(&[3000, 1000, 2000]);
        assert!(close(odd.median_us, 2.0));
        assert!(close(odd.p99_us, 3.0));
    }

    #[test]
    fn thresholds_validate_names_the_key() {
        assert_eq!(Thresholds::default().validate(), Ok(()));
        let bad = Thresholds {
            stop_distance_m: -0.01,
            ..Thresholds::default()
        };
        let e = bad.validate().unwrap_err();
        assert_eq!(
            e.to_string(),
            "scenario.stop_distance_m = -0.01 outside (0, inf)"
        );
        let bad = Thresholds {
            speed_margin: f64::NAN,
            ..Thresholds::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("scenario.speed_margin = NaN"));
        let bad = Thresholds {
            stop_distance_m: 0.2,
            ..Thresholds::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(ThresholdsError::StopBeyondSafety { .. })
        ));
        let parsed: Thresholds = serde_json::from_str(r#"{"safety_distance_m": 0.2}"#).unwrap();
        assert_eq!(parsed.safety_distance_m, 0.2);
        assert_eq!(parsed.stop_distance_m, 0.05);
        assert!(serde_json::from_str::<Thresholds>(r#"{"safety": 0.2}"#).is_err());
    }
}
