//! `summary.md`: d-APF against DLS-APF per scenario, and our step and task times beside the
//! thesis's Tables 8.4 and 8.5.

use std::fmt::Write as _;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::metrics::{Metrics, ProtectiveStops, StepStats, StepTimes};
use crate::trace::{RunMeta, N};

/// A scenario with more variants than this is folded into one column per controller.
const MAX_VARIANT_COLUMNS: usize = 4;

/// The controllers compared, in column order: (RunMeta.controller, label).
const CONTROLLERS: [(&str, &str); 2] = [("dls", "DLS-APF"), ("dapf", "d-APF")];

/// What a thesis value measures, and so which of our numbers stands beside it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Quantity {
    /// Mean APF step ("component"), ms.
    ComponentMeanMs,
    /// Standard deviation of the APF step, ms.
    ComponentStdMs,
    /// Longest APF step, ms.
    ComponentMaxMs,
    /// Shortest APF step, ms.
    ComponentMinMs,
    /// Mean driver step ("controller"), ms.
    ControllerMeanMs,
    /// Standard deviation of the driver step, ms.
    ControllerStdMs,
    /// Longest driver step, ms.
    ControllerMaxMs,
    /// Shortest driver step, ms.
    ControllerMinMs,
    /// Mean pick & place cycle without obstacle, s.
    TaskNoObstacleS,
    /// Mean pick & place cycle with an obstacle, s.
    TaskObstacleS,
}

impl Quantity {
    fn label(self) -> &'static str {
        match self {
            Self::ComponentMeanMs => "component (APF step) mean [ms]",
            Self::ComponentStdMs => "component (APF step) std [ms]",
            Self::ComponentMaxMs => "component (APF step) max [ms]",
            Self::ComponentMinMs => "component (APF step) min [ms]",
            Self::ControllerMeanMs => "controller (driver step) mean [ms]",
            Self::ControllerStdMs => "controller (driver step) std [ms]",
            Self::ControllerMaxMs => "controller (driver step) max [ms]",
            Self::ControllerMinMs => "controller (driver step) min [ms]",
            Self::TaskNoObstacleS => "task no obs. (pickplace) [s]",
            Self::TaskObstacleS => "task obs. (pickplace) [s]",
        }
    }
}

/// One value pair of the thesis: benchmark (DLS-APF) and d-APF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThesisValue {
    /// The thesis table, e.g. `8.4`.
    pub table: &'static str,
    /// The robot and test of the column.
    pub case: &'static str,
    /// What is measured.
    pub quantity: Quantity,
    /// The benchmark (DLS-APF) value.
    pub dls: f64,
    /// The d-APF value.
    pub dapf: f64,
}

const fn tv(
    table: &'static str,
    case: &'static str,
    quantity: Quantity,
    dls: f64,
    dapf: f64,
) -> ThesisValue {
    ThesisValue {
        table,
        case,
        quantity,
        dls,
        dapf,
    }
}

/// The thesis's numbers, copied from `shared/seed/000_3054149b5a16d3cb.txt`: Table 8.4
/// ("Results summary of the RTT ROS Controllers simulated performance tests", ms and s) and
/// Table 8.5 ("… real time suitability tests", UR10e, ms). Benchmark = DLS-APF.
pub const THESIS_VALUES: [ThesisValue; 20] = {
    use Quantity::*;
    const UR_S: &str = "UR10e sim, static obstacle";
    const UR_D: &str = "UR10e sim, dynamic obstacle";
    const SU_S: &str = "SUPSI sim, static obstacle";
    const SU_D: &str = "SUPSI sim, dynamic obstacle";
    const RT: &str = "UR10e real time";
    [
        tv("8.4", UR_S, ComponentMeanMs, 1.3474, 1.265),
        tv("8.4", UR_D, ComponentMeanMs, 1.3751, 1.3239),
        tv("8.4", SU_S, ComponentMeanMs, 2.137, 1.804),
        tv("8.4", SU_D, ComponentMeanMs, 2.183, 1.804),
        tv("8.4", UR_S, ControllerMeanMs, 2.0504, 2.3839),
        tv("8.4", UR_D, ControllerMeanMs, 2.0949, 2.2558),
        tv("8.4", SU_S, ControllerMeanMs, 1.6562, 1.794),
        tv("8.4", SU_D, ControllerMeanMs, 1.555, 1.626),
        tv("8.4", SU_S, TaskNoObstacleS, 95.506, 54.036),
        tv("8.4", SU_D, TaskNoObstacleS, 93.998, 56.339),
        tv("8.4", SU_S, TaskObstacleS, 113.31, 70.287),
        tv("8.4", SU_D, TaskObstacleS, 99.124, 59.877),
        tv("8.5", RT, ComponentMeanMs, 0.4457, 0.3676),
        tv("8.5", RT, ComponentStdMs, 0.1584, 0.0828),
        tv("8.5", RT, ComponentMaxMs, 2.1414, 1.9837),
        tv("8.5", RT, ComponentMinMs, 0.2248, 0.1795),
        tv("8.5", RT, ControllerMeanMs, 0.1010, 0.1063),
        tv("8.5", RT, ControllerStdMs, 0.0222, 0.0230),
        tv("8.5", RT, ControllerMaxMs, 1.4349, 1.3383),
        tv("8.5", RT, ControllerMinMs, 0.0225, 0.0233),
    ]
};

/// Why [`write_summary`] failed.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SummaryError {
    /// The output directory could not be created.
    #[error("creating directory {}: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// `summary.md` could not be written.
    #[error("writing {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
}

/// Writes `dir/summary.md` (creating `dir`) and returns its path.
///
/// One table per scenario (the part of `RunMeta.scenario` before the first `/`), a column per
/// variant and controller (DLS-APF, then d-APF); a scenario with more than
/// four variants, and several runs of one variant, are folded: minima over
/// runs, counts and times summed, task time and mean errors averaged, maxima over runs. Then
/// the thesis's Tables 8.4 and 8.5 beside our APF ("component") and driver ("controller")
/// step times, pooled over all runs of a controller, and our pickplace task times (runs
/// without an obstacle, i.e. infinite separation, against runs with one).
pub fn write_summary(
    dir: &Path,
    runs: &[(RunMeta, Metrics, StepTimes)],
) -> Result<PathBuf, SummaryError> {
    fs::create_dir_all(dir).map_err(|source| SummaryError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let path = dir.join("summary.md");
    fs::write(&path, summary_markdown(runs)).map_err(|source| SummaryError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

fn group_of(meta: &RunMeta) -> &str {
    meta.scenario.split('/').next().unwrap_or("")
}

fn variant_of(meta: &RunMeta) -> &str {
    meta.scenario.split_once('/').map_or("", |(_, v)| v)
}

/// Distinct values in first-seen order.
fn distinct<'a>(items: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for i in items {
        if !out.contains(&i) {
            out.push(i);
        }
    }
    out
}

fn summary_markdown(runs: &[(RunMeta, Metrics, StepTimes)]) -> String {
    let mut md = String::new();
    md.push_str("# Scenario summary: d-APF against DLS-APF\n\n");
    let _ = writeln!(
        md,
        "{} runs. Deterministic metrics (metrics.json) per scenario; wall-clock step times \
         (timing.json) only in the comparison with the thesis.\n",
        runs.len()
    );
    for group in distinct(runs.iter().map(|r| group_of(&r.0))) {
        let in_group: Vec<&(RunMeta, Metrics, StepTimes)> =
            runs.iter().filter(|r| group_of(&r.0) == group).collect();
        let variants = distinct(in_group.iter().map(|r| variant_of(&r.0)));
        let folded = variants.len() > MAX_VARIANT_COLUMNS;
        let _ = writeln!(md, "## {group}\n");
        purposes(&mut md, &in_group, folded);
        if folded {
            let _ = writeln!(
                md,
                "{} variants folded per controller: minima over runs, counts and times summed, \
                 task time and mean errors averaged, maxima over runs.\n",
                variants.len()
            );
        }
        let column_variants: Vec<Option<&str>> = if folded {
            vec![None]
        } else {
            variants.iter().map(|v| Some(*v)).collect()
        };
        let mut columns: Vec<(String, Option<Metrics>)> = Vec::new();
        for variant in &column_variants {
            for (id, label) in CONTROLLERS {
                let matching: Vec<&Metrics> = in_group
                    .iter()
                    .filter(|r| {
                        r.0.controller == id && variant.is_none_or(|v| variant_of(&r.0) == v)
                    })
                    .map(|r| &r.1)
                    .collect();
                let head = match variant {
                    Some(v) if !v.is_empty() => format!("{v} {label}"),
                    _ => label.to_string(),
                };
                let runs_note = match matching.len() {
                    0 | 1 => String::new(),
                    n => format!(" ({n} runs)"),
                };
                columns.push((format!("{head}{runs_note}"), fold(&matching)));
            }
        }
        metrics_table(&mut md, &columns);
    }
    thesis_section(&mut md, runs);
    md
}

/// One line per scene of a group: what it tests (`RunMeta::purpose`), each distinct line
/// once; a folded group's runs share one line.
fn purposes(md: &mut String, runs: &[&(RunMeta, Metrics, StepTimes)], folded: bool) {
    let mut seen: Vec<&str> = Vec::new();
    for (meta, _, _) in runs {
        let purpose = meta.purpose.as_str();
        if purpose.is_empty() || seen.contains(&purpose) {
            continue;
        }
        seen.push(purpose);
        let variant = variant_of(meta);
        if folded || variant.is_empty() {
            let _ = writeln!(md, "- tests: {purpose}");
        } else {
            let _ = writeln!(md, "- `{variant}` tests: {purpose}");
        }
    }
    if !seen.is_empty() {
        md.push('\n');
    }
}

/// Folds several runs' metrics into one (see [`write_summary`]); `None` without runs.
fn fold(runs: &[&Metrics]) -> Option<Metrics> {
    let (first, rest) = runs.split_first()?;
    let mut m = (*first).clone();
    let n = runs.len() as f64;
    let mut task_times: Vec<f64> = first.task_time_s.into_iter().collect();
    let mut rearm_times: Vec<f64> = first.task_time_rearm_s.into_iter().collect();
    m.tracking_error_mean_rad = first.tracking_error_mean_rad.map(|e| e / n);
    let mut lost_s = first.time_lost_per_repulsion_s.unwrap_or(0.0) * first.repulsion_events as f64;
    for r in rest {
        m.min_separation_m = m.min_separation_m.min(r.min_separation_m);
        m.min_tcp_separation_m = m.min_tcp_separation_m.min(r.min_tcp_separation_m);
        m.time_below_safety_s += r.time_below_safety_s;
        m.moving_contacts += r.moving_contacts;
        m.max_speed_ratio = m.max_speed_ratio.max(r.max_speed_ratio);
        m.max_speed_ratio_task = m.max_speed_ratio_task.max(r.max_speed_ratio_task);
        m.max_speed_ratio_repulsion = m.max_speed_ratio_repulsion.max(r.max_speed_ratio_repulsion);
        m.resume_overshoot = m.resume_overshoot.max(r.resume_overshoot);
        lost_s += r.time_lost_per_repulsion_s.unwrap_or(0.0) * r.repulsion_events as f64;
        m.repulsion_events += r.repulsion_events;
        m.tcp_max_displacement_m = m.tcp_max_displacement_m.max(r.tcp_max_displacement_m);
        for (a, b) in m.blocked_s.iter_mut().zip(r.blocked_s) {
            *a += b;
        }
        m.final_tcp_error_m = m.final_tcp_error_m.max(r.final_tcp_error_m);
        m.joint_limit_violations += r.joint_limit_violations;
        m.min_abs_det_j_tcp = m.min_abs_det_j_tcp.min(r.min_abs_det_j_tcp);
        m.min_abs_f_q3 = m.min_abs_f_q3.min(r.min_abs_f_q3);
        m.min_abs_h_q2q3 = m.min_abs_h_q2q3.min(r.min_abs_h_q2q3);
        m.min_abs_g_q5 = m.min_abs_g_q5.min(r.min_abs_g_q5);
        let (a, b) = (&mut m.protective_stops, r.protective_stops);
        *a = ProtectiveStops {
            events: a.events + b.events,
            speed: a.speed + b.speed,
            singularity: a.singularity + b.singularity,
            proximity: a.proximity + b.proximity,
            non_critical: a.non_critical + b.non_critical,
        };
        task_times.extend(r.task_time_s);
        rearm_times.extend(r.task_time_rearm_s);
        m.loops_completed += r.loops_completed;
        for j in 0..N {
            m.tracking_error_mean_rad[j] += r.tracking_error_mean_rad[j] / n;
            m.tracking_error_max_rad[j] =
                m.tracking_error_max_rad[j].max(r.tracking_error_max_rad[j]);
        }
        m.duration_s += r.duration_s;
    }
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    m.task_time_s = mean(&task_times);
    m.task_time_rearm_s = mean(&rearm_times);
    m.time_lost_per_repulsion_s =
        (m.repulsion_events > 0).then(|| lost_s / m.repulsion_events as f64);
    Some(m)
}

/// A number with 4 significant digits; "–" when not finite.
fn num(x: f64) -> String {
    if !x.is_finite() {
        return "–".into();
    }
    let a = x.abs();
    if a == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{x:.3e}")
    }
}

fn metrics_table(md: &mut String, columns: &[(String, Option<Metrics>)]) {
    type Row = (String, fn(&Metrics) -> String);
    let mut rows: Vec<Row> = vec![
        ("min separation [m]".into(), |m| num(m.min_separation_m)),
        ("min TCP separation [m]".into(), |m| {
            num(m.min_tcp_separation_m)
        }),
        ("time below safety distance [s]".into(), |m| {
            num(m.time_below_safety_s)
        }),
        ("moving contacts [events]".into(), |m| {
            m.moving_contacts.to_string()
        }),
        ("max TCP displacement [m]".into(), |m| {
            num(m.tcp_max_displacement_m)
        }),
        ("final TCP error [m]".into(), |m| num(m.final_tcp_error_m)),
        ("max speed ratio".into(), |m| num(m.max_speed_ratio)),
        ("max speed over the planned, no repulsion".into(), |m| {
            num(m.max_speed_ratio_task)
        }),
        ("max speed over the planned, repulsion".into(), |m| {
            num(m.max_speed_ratio_repulsion)
        }),
        ("resume overshoot over the planned speed".into(), |m| {
            num(m.resume_overshoot)
        }),
        ("repulsion events".into(), |m| {
            m.repulsion_events.to_string()
        }),
        ("task time lost per repulsion event [s]".into(), |m| {
            m.time_lost_per_repulsion_s.map_or("–".into(), num)
        }),
        ("joint-limit violations [samples]".into(), |m| {
            m.joint_limit_violations.to_string()
        }),
        ("min abs(det J_TCP)".into(), |m| num(m.min_abs_det_j_tcp)),
        ("min abs(f(q3)) (eq. 7.13)".into(), |m| num(m.min_abs_f_q3)),
        ("min abs(h(q2,q3)) [m] (eq. 7.13)".into(), |m| {
            num(m.min_abs_h_q2q3)
        }),
        ("min abs(g(q5)) (eq. 7.14)".into(), |m| num(m.min_abs_g_q5)),
        ("protective stops [events]".into(), |m| {
            m.protective_stops.events.to_string()
        }),
        ("… for speed".into(), |m| {
            m.protective_stops.speed.to_string()
        }),
        ("… for singularity".into(), |m| {
            m.protective_stops.singularity.to_string()
        }),
        ("… for proximity".into(), |m| {
            m.protective_stops.proximity.to_string()
        }),
        ("non-critical stops (speed or singularity)".into(), |m| {
            m.protective_stops.non_critical.to_string()
        }),
        ("task time [s]".into(), |m| {
            m.task_time_s.map_or("–".into(), num)
        }),
        ("task time with re-arms [s]".into(), |m| {
            m.task_time_rearm_s.map_or("–".into(), num)
        }),
        ("loops completed".into(), |m| m.loops_completed.to_string()),
    ];
    const MEAN: [fn(&Metrics) -> String; N] = [
        |m| num(m.tracking_error_mean_rad[0]),
        |m| num(m.tracking_error_mean_rad[1]),
        |m| num(m.tracking_error_mean_rad[2]),
        |m| num(m.tracking_error_mean_rad[3]),
        |m| num(m.tracking_error_mean_rad[4]),
        |m| num(m.tracking_error_mean_rad[5]),
    ];
    const MAX: [fn(&Metrics) -> String; N] = [
        |m| num(m.tracking_error_max_rad[0]),
        |m| num(m.tracking_error_max_rad[1]),
        |m| num(m.tracking_error_max_rad[2]),
        |m| num(m.tracking_error_max_rad[3]),
        |m| num(m.tracking_error_max_rad[4]),
        |m| num(m.tracking_error_max_rad[5]),
    ];
    for (j, f) in MEAN.into_iter().enumerate() {
        rows.push((format!("tracking error mean q{} [rad]", j + 1), f));
    }
    for (j, f) in MAX.into_iter().enumerate() {
        rows.push((format!("tracking error max q{} [rad]", j + 1), f));
    }
    rows.push(("duration [s]".into(), |m| num(m.duration_s)));

    md.push_str("| metric |");
    for (head, _) in columns {
        let _ = write!(md, " {head} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---:|".repeat(columns.len()));
    md.push('\n');
    for (label, value) in &rows {
        let _ = write!(md, "| {label} |");
        for (_, m) in columns {
            let _ = write!(md, " {} |", m.as_ref().map_or("no run".into(), value));
        }
        md.push('\n');
    }
    md.push('\n');
}

/// Step statistics pooled over runs: count-weighted mean and variance, extreme min and max.
fn pooled(stats: impl Iterator<Item = StepStats>) -> Option<(f64, f64, f64, f64)> {
    let (mut n, mut sum, mut sum_sq) = (0.0, 0.0, 0.0);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in stats.filter(|s| s.count > 0) {
        let c = s.count as f64;
        n += c;
        sum += c * s.mean_us;
        sum_sq += c * (s.std_us * s.std_us + s.mean_us * s.mean_us);
        lo = lo.min(s.min_us);
        hi = hi.max(s.max_us);
    }
    (n > 0.0).then(|| {
        let mean = sum / n;
        let var = (sum_sq / n - mean * mean).max(0.0);
        (mean, var.sqrt(), lo, hi)
    })
}

/// Our value of thesis value `v` for controller `id` over `runs`, if any run gives one. The
/// obstacle task time of a "static" thesis case is taken from pickplace runs whose variant
/// says `static`, that of the other cases from the other pickplace runs with an obstacle.
fn ours(v: &ThesisValue, id: &str, runs: &[(RunMeta, Metrics, StepTimes)]) -> Option<f64> {
    use Quantity::*;
    let mine = || runs.iter().filter(move |r| r.0.controller == id);
    let ms =
        |(mean, std, lo, hi): (f64, f64, f64, f64), pick: usize| [mean, std, hi, lo][pick] * 1e-3;
    let apf = || pooled(mine().map(|r| r.2.apf));
    let driver = || pooled(mine().map(|r| r.2.driver));
    let task = |with_obstacle: bool| {
        let times: Vec<f64> = mine()
            .filter(|r| group_of(&r.0) == "pickplace")
            .filter(|r| r.1.min_separation_m.is_finite() == with_obstacle)
            .filter(|r| {
                !with_obstacle || variant_of(&r.0).contains("static") == v.case.contains("static")
            })
            .filter_map(|r| r.1.task_time_s)
            .collect();
        (!times.is_empty()).then(|| times.iter().sum::<f64>() / times.len() as f64)
    };
    match v.quantity {
        ComponentMeanMs => apf().map(|p| ms(p, 0)),
        ComponentStdMs => apf().map(|p| ms(p, 1)),
        ComponentMaxMs => apf().map(|p| ms(p, 2)),
        ComponentMinMs => apf().map(|p| ms(p, 3)),
        ControllerMeanMs => driver().map(|p| ms(p, 0)),
        ControllerStdMs => driver().map(|p| ms(p, 1)),
        ControllerMaxMs => driver().map(|p| ms(p, 2)),
        ControllerMinMs => driver().map(|p| ms(p, 3)),
        TaskNoObstacleS => task(false),
        TaskObstacleS => task(true),
    }
}

fn thesis_section(md: &mut String, runs: &[(RunMeta, Metrics, StepTimes)]) {
    md.push_str(
        "## Beside the thesis (Tables 8.4 and 8.5)\n\n\
         Thesis: Orocos/ROS components, \"Benchmark\" = DLS-APF; Table 8.4 in simulation \
         (task times of the SUPSI robot only), Table 8.5 on the real UR10e at 500 Hz. Ours: \
         wall-clock times of the pure APF step (\"component\") and driver-core step \
         (\"controller\") in the lockstep scenario runner, pooled over every run of a \
         controller, and the mean pickplace loop time of runs without an obstacle (infinite \
         separation) and with one (the `static` variant beside the static-obstacle tests, \
         the others beside the dynamic ones). \"–\": no run gave the value. The thesis's \
         d-APF cycles are about 40 % shorter than DLS-APF's with and without an obstacle \
         alike, so they come from its simulation's time base, not from the control law: a \
         lockstep clock, where both controllers follow the same reference timeline, cannot \
         reproduce them (compare the \"task time with re-arms\" rows instead).\n\n",
    );
    md.push_str(
        "| table | case | quantity | thesis DLS-APF | thesis d-APF | ours DLS-APF | ours d-APF |\n\
         |---|---|---|---:|---:|---:|---:|\n",
    );
    for v in &THESIS_VALUES {
        let [dls, dapf] = CONTROLLERS.map(|(id, _)| ours(v, id, runs).map_or("–".into(), num));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {dls} | {dapf} |",
            v.table,
            v.case,
            v.quantity.label(),
            num(v.dls),
            num(v.dapf)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests::trace;
    use crate::metrics::Thresholds;
    use crate::trace::Trace;

    fn run(scenario: &str, controller: &str, loop_every: u64, obstacle: bool) -> Trace {
        let mut t = trace(600);
        t.meta.scenario = scenario.into();
        t.meta.controller = controller.into();
        for (k, s) in t.samples.iter_mut().enumerate() {
            s.loop_index = k as u64 / loop_every;
            if obstacle {
                s.separation_m = 0.3;
            }
        }
        let base = if controller == "dapf" {
            300_000
        } else {
            400_000
        };
        t.apf_step_ns = (0..100).map(|k| base + k * 1_000).collect();
        t.driver_step_ns = vec![100_000; 50];
        t
    }

    fn entry(t: &Trace) -> (RunMeta, Metrics, StepTimes) {
        (
            t.meta.clone(),
            Metrics::from_trace(t, &Thresholds::default()),
            StepTimes::from_trace(t),
        )
    }

    #[test]
    fn summary_has_both_controllers_and_the_thesis_values() {
        let runs: Vec<_> = [
            run("pickplace/none", "dls", 200, false),
            run("pickplace/none", "dapf", 150, false),
            run("pickplace/static", "dls", 300, true),
            run("pickplace/static", "dapf", 100, true),
            run("pickplace/dynamic", "dls", 250, true),
            run("pickplace/dynamic", "dapf", 120, true),
            run("holding/pivoting-on", "dapf", 1000, true),
        ]
        .iter()
        .map(entry)
        .collect();
        let dir = std::env::temp_dir().join(format!("dapf-report-{}-summary", std::process::id()));
        let path = write_summary(&dir, &runs).unwrap();
        let md = fs::read_to_string(&path).unwrap();
        assert!(md.contains("## pickplace"), "{md}");
        assert!(
            md.contains("| metric | none DLS-APF | none d-APF | static DLS-APF | static d-APF | dynamic DLS-APF | dynamic d-APF |"),
            "{md}"
        );
        // holding has no DLS run: its column says so.
        assert!(md.contains("| metric | pivoting-on DLS-APF | pivoting-on d-APF |"));
        assert!(md.contains("no run"));
        // What each scene tests, each distinct line once.
        assert!(
            md.contains("## pickplace\n\n- `none` tests: what the test scene tests\n\n"),
            "{md}"
        );
        assert_eq!(md.matches("tests: what the test scene tests").count(), 2);
        // Task times: 200, 150, … samples of 10 ms per loop.
        assert!(
            md.contains("| task time [s] | 2.000 | 1.500 | 3.000 | 1.000 | 2.500 | 1.200 |"),
            "{md}"
        );
        // Thesis values, beside ours.
        for v in [
            "1.347", "1.265", "2.050", "2.384", "0.4457", "0.3676", "2.141", "1.984", "113.3",
            "70.29",
        ] {
            assert!(md.contains(v), "thesis value {v} missing\n{md}");
        }
        // Ours: APF mean of dls = 0.4495 ms (400..499 µs), driver 0.1 ms; task no obs. 2 s / 1.5 s.
        assert!(
            md.contains("| 8.5 | UR10e real time | component (APF step) mean [ms] | 0.4457 | 0.3676 | 0.4495 | 0.3495 |"),
            "{md}"
        );
        assert!(md.contains("| 8.5 | UR10e real time | controller (driver step) max [ms] | 1.435 | 1.338 | 0.1000 | 0.1000 |"));
        assert!(md.contains("| 8.4 | SUPSI sim, static obstacle | task no obs. (pickplace) [s] | 95.51 | 54.04 | 2.000 | 1.500 |"), "{md}");
        assert!(md.contains("| 8.4 | SUPSI sim, dynamic obstacle | task obs. (pickplace) [s] | 99.12 | 59.88 | 2.500 | 1.200 |"));
        assert!(md.contains("| 8.4 | SUPSI sim, static obstacle | task obs. (pickplace) [s] | 113.3 | 70.29 | 3.000 | 1.000 |"));
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn many_variants_fold_into_one_column_per_controller() {
        let mut runs = Vec::new();
        for i in 0..6 {
            for c in ["dls", "dapf"] {
                let mut t = run(&format!("random/{i}"), c, 10_000, true);
                t.samples[i].separation_m = 0.01 * (i + 1) as f64;
                t.samples[50].separation_m = 0.02; // a proximity stop in every run
                runs.push(entry(&t));
            }
        }
        let md = summary_markdown(&runs);
        assert!(md.contains("6 variants folded"));
        assert!(
            md.contains("## random\n\n- tests: what the test scene tests\n"),
            "{md}"
        );
        assert!(
            md.contains("| metric | DLS-APF (6 runs) | d-APF (6 runs) |"),
            "{md}"
        );
        assert!(
            md.contains("| min separation [m] | 0.01000 | 0.01000 |"),
            "{md}"
        );
        // Below the 0.05 m stop distance: sample i (runs 0–3 only: 0.01…0.04 m) and sample
        // 50, two separate entries, so 4 · 2 + 2 · 1 = 10 events per controller.
        assert!(md.contains("| … for proximity | 10 | 10 |"), "{md}");
        assert!(md.contains("| duration [s] | 36.00 | 36.00 |"));
    }

    #[test]
    fn numbers_format_with_four_significant_digits() {
        assert_eq!(num(1.3474), "1.347");
        assert_eq!(num(113.31), "113.3");
        assert_eq!(num(0.0222), "0.02220");
        assert_eq!(num(2.5e-5), "2.500e-5");
        assert_eq!(num(f64::INFINITY), "–");
        assert_eq!(num(0.0), "0");
    }
}
