//! The trajectory supervisor (issue 18) on the real driver core: after the arm has been held
//! back — its limits clamped, a repulsion, a stop — it resumes at no more than the task's
//! planned speed, and it re-joins the path with a planned segment instead of a PID sprint.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

mod common;

use common::{free, setup, Ideal};
use dapf_driver::{ApfTerms, DriveMode, DriverConfig, DriverCore, DriverOutput, Task, TaskConfig};

/// What happened after the release of one episode.
#[derive(Debug, Default)]
struct After {
    /// Largest |dq_cmd[j]| / planned[j] over the joints and every cycle after the release.
    max_ratio: f64,
    /// The same over the second half of the episode.
    max_ratio_during: f64,
    /// Whether a re-join segment commanded some cycle after the release.
    rejoined: bool,
    /// Largest tracking-error norm in the last second.
    final_error: f64,
    /// Task time gained after the release, s.
    progress_s: f64,
    /// Waypoints reached, in order, after the release.
    waypoints: Vec<usize>,
    /// Waypoints of the task's loop.
    loop_waypoints: usize,
}

impl After {
    /// Issue 18's bound after the release: every joint at most 1.05 × its planned speed at
    /// every cycle; and the task goes on (more than 3 s of task time in 4 s), back on its
    /// path, no waypoint skipped.
    fn assert_resumed(&self, what: &str) {
        println!("{what}: {self:?}");
        assert!(self.max_ratio <= 1.05, "{what}: {self:?}");
        assert!(self.progress_s > 3.0, "{what}: {self:?}");
        assert!(self.final_error < 0.02, "{what}: {self:?}");
        let in_order = self
            .waypoints
            .windows(2)
            .all(|w| w[1] == (w[0] + 1) % self.loop_waypoints);
        assert!(in_order, "{what}: {self:?}");
    }
}

fn norm(v: &[f64; 6]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Tracks freely for `lead_s`, applies `episode` to every APF command for `hold_s`, then
/// tracks freely for `after_s`. `None` from `episode` means no command (silence).
fn run(
    lead_s: f64,
    hold_s: f64,
    after_s: f64,
    episode: impl Fn(ApfTerms) -> Option<ApfTerms>,
) -> After {
    let cfg = DriverConfig::default();
    let (task, tc): (Task, TaskConfig) = setup(&cfg);
    let planned: [f64; 6] =
        std::array::from_fn(|j| cfg.speed_scale * task.planned_speed_rad_s()[j]);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut out = DriverOutput::default();
    let cycles = |s: f64| (s * cfg.rate_hz).round() as usize;
    let ratio = |out: &DriverOutput| {
        (0..6)
            .map(|j| out.dq_cmd[j].abs() / planned[j])
            .fold(0.0, f64::max)
    };
    let mut after = After {
        loop_waypoints: task.joint_waypoints().len(),
        ..After::default()
    };
    let mut last_stamp = 0;
    for _ in 0..cycles(lead_s) {
        let t = robot.t_ns;
        robot.step(&mut core, &task, Some(free(t)), &mut out);
        last_stamp = t;
    }
    for k in 0..cycles(hold_s) {
        let t = robot.t_ns;
        let apf = episode(free(t));
        if apf.is_some() {
            last_stamp = t;
        }
        // Silence: the last command ages and goes stale.
        let apf = apf.or(Some(free(last_stamp)));
        robot.step(&mut core, &task, apf, &mut out);
        // The second half of the episode: the arm has braked to what it allows.
        if 2 * k >= cycles(hold_s) {
            after.max_ratio_during = after.max_ratio_during.max(ratio(&out));
        }
    }
    let tau0 = out.task_time_s;
    let n = cycles(after_s);
    let mut waypoint = task.sample(out.task_time_s).waypoint;
    for k in 0..n {
        let t = robot.t_ns;
        robot.step(&mut core, &task, Some(free(t)), &mut out);
        assert_eq!(out.mode, DriveMode::Tracking);
        after.max_ratio = after.max_ratio.max(ratio(&out));
        after.rejoined |= out.rejoining;
        if k + cycles(1.0) >= n {
            after.final_error = after.final_error.max(norm(&out.tracking_error));
        }
        let w = task.sample(out.task_time_s).waypoint;
        if w != waypoint {
            after.waypoints.push(w);
            waypoint = w;
        }
    }
    after.progress_s = out.task_time_s - tau0;
    after
}

/// The episode starts at these task times: standing, accelerating, at full speed, braking.
const LEADS_S: [f64; 8] = [0.3, 0.9, 1.6, 2.4, 3.1, 4.2, 5.5, 7.0];

#[test]
fn limits_clamped_to_a_tenth_then_released_resume_at_the_planned_speed() {
    let cfg = DriverConfig::default();
    for lead in LEADS_S {
        let after = run(lead, 0.5, 4.0, |mut apf| {
            for j in 0..6 {
                apf.q_dot_max[j] = 0.1 * cfg.velocity_limit_rad_s[j];
                apf.q_dot_min[j] = -0.1 * cfg.velocity_limit_rad_s[j];
            }
            Some(apf)
        });
        // Held to a tenth of the limits, a fifth of the planned speed.
        assert!(after.max_ratio_during <= 0.2 + 1e-9, "{lead}: {after:?}");
        after.assert_resumed(&format!("limits from {lead} s"));
    }
}

#[test]
fn a_repulsion_episode_rejoins_the_path_at_the_planned_speed() {
    let mut rejoins = 0;
    for lead in LEADS_S {
        let after = run(lead, 0.5, 4.0, |mut apf| {
            apf.q_dot_rep = [0.3, -0.3, 0.4, 0.0, 0.0, 0.0];
            Some(apf)
        });
        after.assert_resumed(&format!("repulsion from {lead} s"));
        rejoins += usize::from(after.rejoined);
    }
    // Pushed 0.15–0.25 rad off the path, the arm re-joins with a segment every time.
    assert_eq!(rejoins, LEADS_S.len());
}

#[test]
fn a_stop_and_resume_comes_back_at_the_planned_speed() {
    for lead in LEADS_S {
        run(lead, 0.5, 4.0, |_| None).assert_resumed(&format!("stop from {lead} s"));
    }
}
