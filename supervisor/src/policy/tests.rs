//! The policy, event by event, with the time in the tests' hands.

use super::*;

const HEARTBEAT: Duration = Duration::from_millis(100);

/// camera <- apf <- driver; the driver stops first. Heartbeat timeout 3 x 100 ms, start
/// timeout 1 s, stop timeout 500 ms; back-off 100 ms doubling to 1 s, 5 restarts per 60 s.
const PIPELINE: &str = r#"
[supervisor]
heartbeat_timeout_periods = 3
start_timeout_ms = 1000
stop_timeout_ms = 500
stop_first = ["driver"]

[processes.camera]
binary = "camera"
backoff_max_ms = 1000

[processes.apf]
binary = "apf"
depends_on = ["camera"]
backoff_max_ms = 1000

[processes.driver]
binary = "driver"
depends_on = ["apf"]
backoff_max_ms = 1000
"#;

const NAMES: [&str; 3] = ["camera", "apf", "driver"];

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn config(text: &str) -> Config {
    Config::parse(text, "test.toml", &[]).expect("valid test configuration")
}

/// One process `solo` with `extra` keys.
fn solo(extra: &str) -> String {
    format!(
        "[supervisor]\nstart_timeout_ms = 1000\nstop_timeout_ms = 500\n\n\
         [processes.solo]\nbinary = \"solo\"\n{extra}\n"
    )
}

fn spawn(name: &str) -> Action {
    Action::Spawn {
        name: name.into(),
        restart: false,
    }
}

fn respawn(name: &str) -> Action {
    Action::Spawn {
        name: name.into(),
        restart: true,
    }
}

fn term(name: &str) -> Action {
    Action::Kill {
        name: name.into(),
        signal: Signal::SIGTERM,
        why: KillReason::Stop,
    }
}

fn stopped(name: &str) -> Action {
    Action::Stopped { name: name.into() }
}

fn exited(name: &str, reason: &str) -> Action {
    Action::Exited {
        name: name.into(),
        reason: reason.into(),
    }
}

fn restarting(name: &str, delay_ms: u64) -> Action {
    Action::Restarting {
        name: name.into(),
        delay: ms(delay_ms),
    }
}

/// A policy and the time.
struct Sim {
    policy: Policy,
    now: Time,
}

impl Sim {
    fn new(text: &str) -> Self {
        let policy = Policy::for_config(&config(text), HEARTBEAT).expect("policy");
        Self {
            policy,
            now: Duration::ZERO,
        }
    }

    /// Moves the clock to `t` (absolute).
    fn at(&mut self, t: Duration) -> &mut Self {
        assert!(t >= self.now, "time runs forward");
        self.now = t;
        self
    }

    fn at_ms(&mut self, t: u64) -> &mut Self {
        self.at(ms(t))
    }

    fn handle(&mut self, event: Event) -> Vec<Action> {
        self.policy.handle(self.now, event)
    }

    fn tick(&mut self) -> Vec<Action> {
        self.handle(Event::Tick)
    }

    fn beat(&mut self, name: &str, state: ProcessState) -> Vec<Action> {
        self.handle(Event::Heartbeat {
            name: name.into(),
            state: Some(state),
        })
    }

    fn healthy(&mut self, name: &str) -> Vec<Action> {
        self.beat(name, ProcessState::Healthy)
    }

    /// A healthy heartbeat from every running process but `except`.
    fn beat_all_except(&mut self, except: &[&str]) {
        let running: Vec<String> = self
            .policy
            .processes()
            .filter(|(n, p)| p.running && !except.contains(n))
            .map(|(n, _)| n.to_owned())
            .collect();
        for name in running {
            self.healthy(&name);
        }
    }

    fn exit(&mut self, name: &str, exit: Exit) -> Vec<Action> {
        self.handle(Event::Exited {
            name: name.into(),
            exit,
            last_line: None,
        })
    }

    fn crash(&mut self, name: &str) -> Vec<Action> {
        self.exit(name, Exit::Code(1))
    }

    fn stop(&mut self) -> Vec<Action> {
        self.handle(Event::StopRequested)
    }

    fn status(&self, name: &str) -> &ProcessStatus {
        self.policy.process(name).expect("process")
    }

    fn state(&self, name: &str) -> RowState {
        self.status(name).state
    }

    /// Runs the start-up of every process in start order to [`Phase::Running`], at t = 0.
    fn start_all(&mut self) {
        let order = self.policy.start_order().to_vec();
        for name in &order {
            assert_eq!(self.tick(), vec![spawn(name)], "{name} spawned");
            self.healthy(name);
        }
        assert_eq!(self.tick(), vec![Action::Running]);
        assert_eq!(self.policy.phase(), Phase::Running);
    }
}

// Start-up and dependencies.

#[test]
fn start_up_spawns_each_process_once_its_dependencies_are_healthy() {
    let mut sim = Sim::new(PIPELINE);
    assert_eq!(sim.policy.phase(), Phase::Starting);
    assert_eq!(sim.tick(), vec![spawn("camera")]);
    assert_eq!(sim.tick(), vec![], "spawned once");
    // Alive but not yet healthy: apf waits.
    assert_eq!(sim.at_ms(5).beat("camera", ProcessState::Starting), vec![]);
    assert_eq!(sim.tick(), vec![]);
    assert_eq!(sim.state("camera"), RowState::Starting);
    assert_eq!(
        sim.at_ms(20).healthy("camera"),
        vec![Action::Healthy {
            name: "camera".into(),
            after: ms(20)
        }]
    );
    assert_eq!(sim.status("camera").healthy_since, Some(ms(20)));
    assert_eq!(sim.tick(), vec![spawn("apf")]);
    sim.at_ms(30).healthy("apf");
    assert_eq!(sim.tick(), vec![spawn("driver")]);
    assert_eq!(sim.policy.phase(), Phase::Starting);
    sim.at_ms(40).healthy("driver");
    assert_eq!(sim.tick(), vec![Action::Running]);
    assert_eq!(sim.policy.phase(), Phase::Running);
    for name in NAMES {
        assert_eq!(sim.state(name), RowState::Healthy);
        assert_eq!(sim.status(name).restarts, 0);
    }
}

#[test]
fn start_up_waits_while_a_dependency_reports_unhealthy() {
    let mut sim = Sim::new(PIPELINE);
    sim.tick();
    sim.healthy("camera");
    assert_eq!(
        sim.beat("camera", ProcessState::Unhealthy),
        vec![Action::Unhealthy {
            name: "camera".into()
        }]
    );
    assert_eq!(sim.tick(), vec![], "apf waits for a healthy camera");
    assert_eq!(
        sim.healthy("camera"),
        vec![],
        "healthy again: no second report"
    );
    assert_eq!(sim.tick(), vec![spawn("apf")]);
}

#[test]
fn start_up_fails_on_the_first_exit_and_stops_the_rest() {
    let mut sim = Sim::new(PIPELINE);
    sim.tick();
    sim.healthy("camera");
    sim.tick();
    assert_eq!(
        sim.at_ms(10).crash("apf"),
        vec![exited("apf", "exited with status 1")]
    );
    assert_eq!(
        sim.state("apf"),
        RowState::Failed,
        "never restarted at start-up"
    );
    assert_eq!(
        sim.tick(),
        vec![
            Action::StartupFailed {
                reason: "apf: exited with status 1".into()
            },
            term("camera"),
        ],
        "the driver never ran; apf is gone; the camera is stopped"
    );
    assert_eq!(sim.policy.phase(), Phase::Failed);
    assert_eq!(sim.policy.error(), Some("apf: exited with status 1"));
    assert_eq!(
        sim.exit("camera", Exit::Code(0)),
        vec![stopped("camera"), Action::Finished]
    );
    assert!(sim.policy.is_finished());
    assert_eq!(sim.policy.phase(), Phase::Failed, "stays failed");
    assert_eq!(sim.state("driver"), RowState::Stopped);
    assert_eq!(sim.state("apf"), RowState::Failed);
    assert_eq!(sim.state("camera"), RowState::Stopped);
}

#[test]
fn start_up_fails_when_a_spawn_fails() {
    let mut sim = Sim::new(PIPELINE);
    assert_eq!(sim.tick(), vec![spawn("camera")]);
    assert_eq!(
        sim.handle(Event::SpawnFailed {
            name: "camera".into(),
            error: "camera: not found next to dapf nor on PATH".into()
        }),
        vec![
            Action::StartupFailed {
                reason: "camera: camera: not found next to dapf nor on PATH".into()
            },
            Action::Finished
        ]
    );
    assert_eq!(sim.policy.phase(), Phase::Failed);
    assert!(!sim.status("camera").running);
    assert_eq!(sim.state("camera"), RowState::Stopped);
}

#[test]
fn start_up_fails_when_a_process_never_reports_healthy() {
    let mut sim = Sim::new(PIPELINE);
    sim.tick();
    sim.at_ms(500).beat("camera", ProcessState::Starting);
    assert_eq!(sim.at_ms(1000).tick(), vec![], "the timeout is 1000 ms");
    let reason = "no healthy heartbeat within 1000 ms of its start";
    assert_eq!(
        sim.at(ms(1000) + Duration::from_nanos(1)).tick(),
        vec![Action::Kill {
            name: "camera".into(),
            signal: Signal::SIGKILL,
            why: KillReason::Fault(reason.into())
        }]
    );
    assert_eq!(sim.at_ms(1100).tick(), vec![], "killed once");
    assert_eq!(
        sim.exit("camera", Exit::Signaled(Signal::SIGKILL)),
        vec![exited("camera", reason)],
        "the kill's reason, not the signal"
    );
    assert_eq!(
        sim.tick(),
        vec![
            Action::StartupFailed {
                reason: format!("camera: {reason}")
            },
            Action::Finished
        ]
    );
}

#[test]
fn stop_during_start_up_stops_what_runs_and_never_spawns_the_rest() {
    let mut sim = Sim::new(PIPELINE);
    sim.tick();
    assert_eq!(sim.stop(), vec![term("camera")]);
    assert_eq!(sim.policy.phase(), Phase::Stopping);
    sim.healthy("camera");
    assert_eq!(sim.tick(), vec![], "no spawn while stopping");
    assert_eq!(
        sim.exit("camera", Exit::Code(0)),
        vec![stopped("camera"), Action::Finished]
    );
    for name in NAMES {
        assert_eq!(sim.state(name), RowState::Stopped, "{name}");
    }
    assert_eq!(sim.policy.error(), None);
}

// Restart policies.

#[test]
fn never_leaves_a_failed_process_failed_and_a_clean_exit_stopped() {
    for (exit, state) in [
        (Exit::Code(2), RowState::Failed),
        (Exit::Signaled(Signal::SIGSEGV), RowState::Failed),
        (Exit::Code(0), RowState::Stopped),
    ] {
        let mut sim = Sim::new(&solo("restart = \"never\""));
        sim.start_all();
        let actions = sim.at_ms(10).exit("solo", exit);
        assert_eq!(actions.len(), 1, "{actions:?}");
        assert_eq!(sim.state("solo"), state, "{exit:?}");
        sim.at_ms(60_000);
        assert_eq!(sim.tick(), vec![], "never restarted");
        assert_eq!(sim.policy.phase(), Phase::Running);
    }
}

#[test]
fn on_failure_restarts_after_an_error_or_a_signal_but_not_after_a_clean_exit() {
    let mut sim = Sim::new(&solo("restart = \"on-failure\""));
    sim.start_all();
    assert_eq!(
        sim.at_ms(1000).crash("solo"),
        vec![
            exited("solo", "exited with status 1"),
            restarting("solo", 100)
        ]
    );
    assert_eq!(sim.state("solo"), RowState::Restarting);
    assert_eq!(sim.status("solo").last_failure, Some(ms(1000)));
    assert_eq!(sim.at_ms(1099).tick(), vec![], "not before the back-off");
    assert_eq!(sim.at_ms(1100).tick(), vec![respawn("solo")]);
    assert_eq!(sim.status("solo").restarts, 1);
    assert_eq!(sim.state("solo"), RowState::Starting);
    sim.healthy("solo");
    assert_eq!(
        sim.at_ms(2000)
            .exit("solo", Exit::Signaled(Signal::SIGSEGV)),
        vec![exited("solo", "killed by SIGSEGV"), restarting("solo", 200)]
    );
    sim.at_ms(2200).tick();
    sim.healthy("solo");
    assert_eq!(
        sim.at_ms(3000).exit("solo", Exit::Code(0)),
        vec![exited("solo", "exited with status 0")]
    );
    assert_eq!(sim.state("solo"), RowState::Stopped);
    assert_eq!(
        sim.status("solo").last_failure,
        Some(ms(2000)),
        "no failure"
    );
    assert_eq!(sim.at_ms(10_000).tick(), vec![]);
}

#[test]
fn on_failure_is_the_default() {
    let mut sim = Sim::new(&solo(""));
    sim.start_all();
    assert_eq!(sim.crash("solo")[1], restarting("solo", 100));
}

#[test]
fn always_restarts_a_clean_exit_too() {
    let mut sim = Sim::new(&solo("restart = \"always\""));
    sim.start_all();
    assert_eq!(
        sim.at_ms(10).exit("solo", Exit::Code(0)),
        vec![
            exited("solo", "exited with status 0"),
            restarting("solo", 100)
        ]
    );
    assert_eq!(sim.status("solo").last_failure, None);
    assert_eq!(sim.at_ms(110).tick(), vec![respawn("solo")]);
}

// Back-off and the restart limit.

#[test]
fn back_off_doubles_up_to_its_cap() {
    let mut sim = Sim::new(&solo(
        "backoff_initial_ms = 100\nbackoff_max_ms = 350\nmax_restarts = 10",
    ));
    sim.start_all();
    let mut t = 0;
    for delay in [100, 200, 350, 350, 350] {
        t += 10;
        assert_eq!(sim.at_ms(t).crash("solo")[1], restarting("solo", delay));
        assert_eq!(sim.at_ms(t + delay - 1).tick(), vec![]);
        t += delay;
        assert_eq!(sim.at_ms(t).tick(), vec![respawn("solo")]);
    }
    assert_eq!(sim.status("solo").restarts, 5);
}

#[test]
fn the_restart_limit_within_the_window_gives_up() {
    let mut sim = Sim::new(&solo("max_restarts = 2\nrestart_window_s = 60"));
    sim.start_all();
    sim.at_ms(1000).crash("solo");
    sim.at_ms(1100).tick();
    sim.at_ms(2000).crash("solo");
    sim.at_ms(2200).tick();
    assert_eq!(
        sim.at_ms(3000).crash("solo"),
        vec![
            exited("solo", "exited with status 1"),
            Action::GaveUp {
                name: "solo".into()
            }
        ]
    );
    let status = sim.status("solo");
    assert_eq!(status.state, RowState::Failed);
    assert_eq!(status.restarts, 2);
    assert_eq!(
        status.last_error.as_deref(),
        Some("exited with status 1; 2 restarts within 60 s, giving up")
    );
    assert_eq!(sim.at_ms(100_000).tick(), vec![], "given up for good");
    assert_eq!(sim.policy.phase(), Phase::Running, "the others run on");
}

#[test]
fn zero_max_restarts_gives_up_at_the_first_exit() {
    let mut sim = Sim::new(&solo("max_restarts = 0"));
    sim.start_all();
    assert_eq!(
        sim.crash("solo")[1],
        Action::GaveUp {
            name: "solo".into()
        }
    );
    assert_eq!(sim.status("solo").restarts, 0);
}

#[test]
fn restarts_older_than_the_window_expire() {
    let mut sim = Sim::new(&solo("max_restarts = 2\nrestart_window_s = 10"));
    sim.start_all();
    sim.at_ms(0).crash("solo");
    sim.at_ms(100).tick();
    sim.at_ms(1000).crash("solo");
    sim.at_ms(1200).tick();
    // 10 s after the first restart, plus a nanosecond: it left the window; the second one
    // has not, so this is restart 2 of the window (200 ms back-off).
    assert_eq!(
        sim.at(ms(10_000) + Duration::from_nanos(1)).crash("solo")[1],
        restarting("solo", 200)
    );
    sim.at_ms(10_300).tick();
    // Long after: every earlier restart expired; the back-off starts over.
    assert_eq!(sim.at_ms(40_000).crash("solo")[1], restarting("solo", 100));
    assert_eq!(sim.status("solo").restarts, 3);
}

#[test]
fn a_restart_exactly_one_window_ago_still_counts() {
    let mut sim = Sim::new(&solo("max_restarts = 2\nrestart_window_s = 10"));
    sim.start_all();
    sim.at_ms(0).crash("solo");
    sim.at_ms(100).tick();
    sim.at_ms(1000).crash("solo");
    sim.at_ms(1200).tick();
    assert_eq!(
        sim.at_ms(10_000).crash("solo")[1],
        Action::GaveUp {
            name: "solo".into()
        }
    );
}

// Heartbeats.

#[test]
fn a_silent_process_is_killed_after_the_heartbeat_timeout_and_restarted() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    sim.at_ms(100).beat_all_except(&[]);
    // 300 ms (3 periods) of silence is tolerated; a nanosecond more is not.
    sim.at_ms(400).beat_all_except(&["apf"]);
    assert_eq!(sim.tick(), vec![]);
    sim.at(ms(400) + Duration::from_nanos(1));
    let reason = "missed heartbeats for 300 ms";
    assert_eq!(
        sim.tick(),
        vec![Action::Kill {
            name: "apf".into(),
            signal: Signal::SIGKILL,
            why: KillReason::Fault(reason.into())
        }]
    );
    assert_eq!(sim.state("apf"), RowState::Unhealthy);
    assert_eq!(
        sim.status("apf").last_failure,
        Some(ms(400) + Duration::from_nanos(1))
    );
    sim.at_ms(450).beat_all_except(&["apf"]);
    assert_eq!(sim.tick(), vec![], "killed once");
    assert_eq!(
        sim.exit("apf", Exit::Signaled(Signal::SIGKILL)),
        vec![exited("apf", reason), restarting("apf", 100)]
    );
    assert_eq!(sim.status("apf").last_error.as_deref(), Some(reason));
    sim.at_ms(550).beat_all_except(&[]);
    assert_eq!(sim.tick(), vec![respawn("apf")]);
}

#[test]
fn the_heartbeat_timeout_is_heartbeat_timeout_periods_long() {
    let text = PIPELINE.replace(
        "heartbeat_timeout_periods = 3",
        "heartbeat_timeout_periods = 5",
    );
    let mut sim = Sim::new(&text);
    assert_eq!(sim.policy.timing().heartbeat_timeout, ms(500));
    sim.start_all();
    sim.at_ms(500).beat_all_except(&["driver"]);
    assert_eq!(sim.tick(), vec![]);
    sim.at_ms(501).beat_all_except(&["driver"]);
    assert!(
        matches!(&sim.tick()[..], [Action::Kill { name, .. }] if name == "driver"),
        "killed after 500 ms"
    );
}

#[test]
fn heartbeats_keep_a_process_alive_even_when_it_reports_unhealthy() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    assert_eq!(
        sim.at_ms(100).beat("apf", ProcessState::Unhealthy),
        vec![Action::Unhealthy { name: "apf".into() }]
    );
    for t in (200..=3000).step_by(200) {
        sim.at_ms(t).beat_all_except(&["apf"]);
        sim.beat("apf", ProcessState::Unhealthy);
        assert_eq!(sim.tick(), vec![], "at {t} ms");
    }
    assert_eq!(sim.state("apf"), RowState::Unhealthy);
    assert_eq!(sim.at_ms(3100).healthy("apf"), vec![]);
    assert_eq!(sim.state("apf"), RowState::Healthy);
    // An unknown reported state still counts as a heartbeat.
    sim.at_ms(3300).beat_all_except(&["apf"]);
    sim.handle(Event::Heartbeat {
        name: "apf".into(),
        state: None,
    });
    assert_eq!(sim.status("apf").last_beat, Some(ms(3300)));
    assert_eq!(sim.state("apf"), RowState::Healthy);
}

#[test]
fn a_restarted_process_must_report_healthy_within_the_start_timeout() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    sim.at_ms(100).crash("camera");
    sim.at_ms(200).beat_all_except(&[]);
    assert_eq!(sim.tick(), vec![respawn("camera")]);
    for t in (400..=1200).step_by(200) {
        sim.at_ms(t).beat_all_except(&["camera"]);
        assert_eq!(sim.tick(), vec![], "at {t} ms");
    }
    sim.at_ms(1201).beat_all_except(&["camera"]);
    assert_eq!(
        sim.tick(),
        vec![Action::Kill {
            name: "camera".into(),
            signal: Signal::SIGKILL,
            why: KillReason::Fault("no healthy heartbeat within 1000 ms of its start".into())
        }]
    );
}

#[test]
fn heartbeats_of_a_process_that_is_not_running_are_ignored() {
    let mut sim = Sim::new(PIPELINE);
    assert_eq!(sim.healthy("camera"), vec![]);
    assert_eq!(sim.state("camera"), RowState::Starting);
    assert_eq!(sim.status("camera").last_beat, None);
    assert_eq!(sim.healthy("nobody"), vec![]);
}

// Dependencies after the start-up.

#[test]
fn a_dead_dependency_is_restarted_alone_and_its_dependants_keep_running() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    assert_eq!(
        sim.at_ms(100).crash("camera"),
        vec![
            exited("camera", "exited with status 1"),
            restarting("camera", 100)
        ],
        "nothing for apf or the driver"
    );
    // apf dies too while the camera is down: it is restarted on its own schedule, without
    // waiting for the camera.
    sim.at_ms(150).crash("apf");
    sim.at_ms(200).beat_all_except(&[]);
    assert_eq!(sim.tick(), vec![respawn("camera")]);
    sim.at_ms(250).beat_all_except(&[]);
    assert_eq!(sim.state("camera"), RowState::Healthy);
    sim.beat("camera", ProcessState::Unhealthy);
    assert_eq!(sim.tick(), vec![respawn("apf")], "the camera is unhealthy");
    assert_eq!(sim.state("driver"), RowState::Healthy);
    assert!(sim.status("driver").running);
}

#[test]
fn the_dependants_of_a_dependency_that_gave_up_keep_running() {
    let mut sim = Sim::new(&PIPELINE.replace(
        "[processes.camera]\nbinary = \"camera\"",
        "[processes.camera]\nbinary = \"camera\"\nrestart = \"never\"",
    ));
    sim.start_all();
    assert_eq!(sim.at_ms(100).crash("camera").len(), 1);
    assert_eq!(sim.state("camera"), RowState::Failed);
    for t in (200..=2000).step_by(200) {
        sim.at_ms(t).beat_all_except(&[]);
        assert_eq!(sim.tick(), vec![], "at {t} ms");
    }
    assert_eq!(sim.state("apf"), RowState::Healthy);
    assert_eq!(sim.state("driver"), RowState::Healthy);
    assert_eq!(sim.policy.phase(), Phase::Running);
}

// Stop.

#[test]
fn stop_goes_driver_first_then_in_reverse_dependency_order_one_at_a_time() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    assert_eq!(sim.at_ms(100).stop(), vec![term("driver")]);
    assert_eq!(sim.policy.phase(), Phase::Stopping);
    assert_eq!(sim.stop(), vec![], "a second request changes nothing");
    assert_eq!(
        sim.at_ms(200).tick(),
        vec![],
        "apf waits for the driver's exit"
    );
    assert_eq!(
        sim.exit("driver", Exit::Code(0)),
        vec![stopped("driver"), term("apf")]
    );
    assert_eq!(
        sim.at_ms(300).exit("apf", Exit::Signaled(Signal::SIGTERM)),
        vec![stopped("apf"), term("camera")]
    );
    assert!(!sim.policy.is_finished());
    assert_eq!(
        sim.exit("camera", Exit::Code(0)),
        vec![stopped("camera"), Action::Finished]
    );
    assert!(sim.policy.is_finished());
    for name in NAMES {
        assert_eq!(sim.state(name), RowState::Stopped, "{name}");
        assert!(!sim.status(name).running);
    }
}

#[test]
fn without_stop_first_the_stop_order_is_the_reverse_start_order() {
    let mut sim = Sim::new(&PIPELINE.replace("stop_first = [\"driver\"]", "stop_first = []"));
    sim.start_all();
    assert_eq!(sim.stop(), vec![term("driver")]);
    assert_eq!(sim.exit("driver", Exit::Code(0))[1], term("apf"));
    // stop_first overrides the dependency order.
    let mut sim =
        Sim::new(&PIPELINE.replace("stop_first = [\"driver\"]", "stop_first = [\"camera\"]"));
    sim.start_all();
    assert_eq!(sim.stop(), vec![term("camera")]);
    assert_eq!(sim.exit("camera", Exit::Code(0))[1], term("driver"));
    assert_eq!(sim.exit("driver", Exit::Code(0))[1], term("apf"));
}

#[test]
fn a_process_that_ignores_sigterm_gets_sigkill_after_the_stop_timeout() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    assert_eq!(sim.at_ms(1000).stop(), vec![term("driver")]);
    assert_eq!(sim.at_ms(1500).tick(), vec![], "the timeout is 500 ms");
    let kill = Action::Kill {
        name: "driver".into(),
        signal: Signal::SIGKILL,
        why: KillReason::StopTimeout(ms(500)),
    };
    assert_eq!(
        sim.at(ms(1500) + Duration::from_nanos(1)).tick(),
        vec![kill]
    );
    assert_eq!(sim.at_ms(1600).tick(), vec![], "killed once");
    assert_eq!(
        sim.exit("driver", Exit::Signaled(Signal::SIGKILL)),
        vec![stopped("driver"), term("apf")]
    );
    assert_eq!(sim.state("driver"), RowState::Stopped);
    // apf's own timeout starts with its SIGTERM.
    assert_eq!(sim.at_ms(2100).tick(), vec![]);
    assert!(matches!(
        &sim.at_ms(2101).tick()[..],
        [Action::Kill { name, signal: Signal::SIGKILL, .. }] if name == "apf"
    ));
}

#[test]
fn stop_cancels_a_pending_restart_and_keeps_a_failed_process_failed() {
    let mut sim = Sim::new(&PIPELINE.replace(
        "[processes.camera]\nbinary = \"camera\"",
        "[processes.camera]\nbinary = \"camera\"\nrestart = \"never\"",
    ));
    sim.start_all();
    sim.at_ms(100).crash("camera");
    assert_eq!(sim.at_ms(110).crash("apf")[1], restarting("apf", 100));
    assert_eq!(sim.stop(), vec![term("driver")]);
    assert_eq!(
        sim.exit("driver", Exit::Code(0)),
        vec![stopped("driver"), Action::Finished],
        "apf waits for a restart, the camera failed: nothing to signal"
    );
    assert_eq!(sim.at_ms(5000).tick(), vec![], "the restart is cancelled");
    assert_eq!(sim.state("apf"), RowState::Stopped);
    assert_eq!(sim.state("camera"), RowState::Failed);
}

#[test]
fn an_exit_during_the_stop_is_not_restarted_and_not_signalled_again() {
    let mut sim = Sim::new(&PIPELINE.replace(
        "binary = \"camera\"",
        "binary = \"camera\"\nrestart = \"always\"",
    ));
    sim.start_all();
    assert_eq!(sim.stop(), vec![term("driver")]);
    assert_eq!(sim.crash("camera"), vec![stopped("camera")]);
    assert_eq!(
        sim.exit("driver", Exit::Code(0)),
        vec![stopped("driver"), term("apf")]
    );
    assert_eq!(
        sim.exit("apf", Exit::Code(0)),
        vec![stopped("apf"), Action::Finished]
    );
    assert_eq!(sim.state("camera"), RowState::Stopped);
}

#[test]
fn no_heartbeat_timeout_while_stopping() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    sim.stop();
    let actions: Vec<Action> = (1..=20).flat_map(|i| sim.at_ms(i * 100).tick()).collect();
    assert_eq!(
        actions,
        vec![Action::Kill {
            name: "driver".into(),
            signal: Signal::SIGKILL,
            why: KillReason::StopTimeout(ms(500)),
        }],
        "only the stop's own SIGKILL"
    );
}

// Spawn failures after the start-up.

#[test]
fn a_restart_that_cannot_spawn_fails_the_process() {
    let mut sim = Sim::new(&solo(""));
    sim.start_all();
    sim.at_ms(100).crash("solo");
    assert_eq!(sim.at_ms(200).tick(), vec![respawn("solo")]);
    assert_eq!(
        sim.handle(Event::SpawnFailed {
            name: "solo".into(),
            error: "/opt/solo: no such executable".into()
        }),
        vec![]
    );
    let status = sim.status("solo");
    assert_eq!(status.state, RowState::Failed);
    assert!(!status.running);
    assert_eq!(
        status.last_error.as_deref(),
        Some("restart failed: /opt/solo: no such executable")
    );
    assert_eq!(sim.at_ms(10_000).tick(), vec![]);
    assert_eq!(sim.policy.phase(), Phase::Running);
}

// Reload.

/// The pipeline after a reload that drops the driver, changes apf's arguments and adds a
/// logger.
fn reloaded() -> (Config, Reload) {
    let old = config(PIPELINE);
    let text = PIPELINE
        .replace(
            "[processes.driver]\nbinary = \"driver\"\ndepends_on = [\"apf\"]\nbackoff_max_ms = 1000\n",
            "[processes.logger]\nbinary = \"logger\"\n",
        )
        .replace("binary = \"apf\"", "binary = \"apf\"\nargs = [\"--fast\"]");
    let new = config(&text);
    let plan = old.plan_reload(&new);
    assert_eq!(plan.stop, ["driver"]);
    assert_eq!(plan.restart, ["apf"]);
    assert_eq!(plan.start, ["logger"]);
    let reload = Reload::new(&plan, &new).expect("reload");
    (new, reload)
}

#[test]
fn reload_stops_the_removed_restarts_the_changed_and_starts_the_new_in_turn() {
    let (new, reload) = reloaded();
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    assert_eq!(
        sim.at_ms(100).handle(Event::Reload(reload)),
        vec![term("driver")]
    );
    assert!(sim.policy.is_reloading());
    assert_eq!(
        sim.exit("driver", Exit::Code(0)),
        vec![stopped("driver"), term("apf")]
    );
    assert!(sim.policy.process("driver").is_none(), "forgotten");
    assert_eq!(
        sim.exit("apf", Exit::Code(0)),
        vec![
            stopped("apf"),
            spawn("apf"),
            spawn("logger"),
            Action::ReloadDone
        ]
    );
    assert!(!sim.policy.is_reloading());
    assert_eq!(sim.status("apf").spec, new.processes["apf"]);
    assert_eq!(sim.status("apf").restarts, 0, "a reload is no restart");
    assert_eq!(sim.policy.start_order(), ["camera", "logger", "apf"]);
    // The new stop order: the reverse of the new start order.
    sim.at_ms(200).beat_all_except(&[]);
    assert_eq!(sim.stop(), vec![term("apf")]);
}

#[test]
fn reload_restarts_a_process_that_waits_for_its_restart_or_gave_up() {
    let (_, reload) = reloaded();
    let mut sim = Sim::new(&PIPELINE.replace(
        "depends_on = [\"camera\"]",
        "depends_on = [\"camera\"]\nrestart = \"never\"",
    ));
    sim.start_all();
    sim.at_ms(50).crash("apf");
    assert_eq!(sim.state("apf"), RowState::Failed);
    assert_eq!(
        sim.at_ms(100).handle(Event::Reload(reload)),
        vec![term("driver")]
    );
    assert_eq!(
        sim.exit("driver", Exit::Code(0)),
        vec![
            stopped("driver"),
            spawn("apf"),
            spawn("logger"),
            Action::ReloadDone
        ]
    );
    assert_eq!(sim.state("apf"), RowState::Starting);
}

#[test]
fn a_reload_without_process_changes_is_done_at_once() {
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    let plan = ReloadPlan {
        live_changed: true,
        ..ReloadPlan::default()
    };
    let reload = Reload::new(&plan, &config(PIPELINE)).expect("reload");
    assert_eq!(sim.handle(Event::Reload(reload)), vec![Action::ReloadDone]);
    assert!(!sim.policy.is_reloading());
}

#[test]
fn a_reload_spawn_that_fails_fails_the_process() {
    let (_, reload) = reloaded();
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    sim.handle(Event::Reload(reload));
    sim.exit("driver", Exit::Code(0));
    sim.exit("apf", Exit::Code(0));
    sim.handle(Event::SpawnFailed {
        name: "logger".into(),
        error: "logger: not found next to dapf nor on PATH".into(),
    });
    assert_eq!(sim.state("logger"), RowState::Failed);
    assert_eq!(
        sim.status("logger").last_error.as_deref(),
        Some("spawn failed: logger: not found next to dapf nor on PATH")
    );
}

#[test]
fn the_others_are_supervised_during_a_reload() {
    let (_, reload) = reloaded();
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    assert_eq!(sim.handle(Event::Reload(reload)), vec![term("driver")]);
    assert_eq!(
        sim.at_ms(10).crash("camera"),
        vec![
            exited("camera", "exited with status 1"),
            restarting("camera", 100)
        ]
    );
    assert_eq!(sim.at_ms(110).tick(), vec![respawn("camera")]);
}

#[test]
fn a_stop_requested_during_a_reload_follows_it() {
    let (_, reload) = reloaded();
    let mut sim = Sim::new(PIPELINE);
    sim.start_all();
    sim.handle(Event::Reload(reload));
    assert_eq!(
        sim.stop(),
        vec![],
        "the reload's stop of the driver goes on"
    );
    assert_eq!(sim.policy.phase(), Phase::Stopping);
    assert_eq!(
        sim.exit("driver", Exit::Code(0)),
        vec![stopped("driver"), term("apf")]
    );
    assert_eq!(
        sim.exit("apf", Exit::Code(0)),
        vec![
            stopped("apf"),
            spawn("apf"),
            spawn("logger"),
            Action::ReloadDone,
            term("apf")
        ]
    );
    assert_eq!(sim.exit("apf", Exit::Code(0))[1], term("logger"));
    assert_eq!(sim.exit("logger", Exit::Code(0))[1], term("camera"));
    assert_eq!(
        sim.exit("camera", Exit::Code(0)),
        vec![stopped("camera"), Action::Finished]
    );
}

#[test]
fn a_reload_is_ignored_unless_running() {
    let (_, reload) = reloaded();
    let mut sim = Sim::new(PIPELINE);
    sim.tick();
    assert_eq!(sim.handle(Event::Reload(reload)), vec![]);
    assert!(!sim.policy.is_reloading());
    assert!(sim.policy.process("driver").is_some());
}

#[test]
fn timing_follows_the_supervisor_section() {
    let supervisor = config(PIPELINE).supervisor;
    assert_eq!(
        Timing::new(&supervisor, HEARTBEAT),
        Timing {
            heartbeat_timeout: ms(300),
            start_timeout: ms(1000),
            stop_timeout: ms(500),
        }
    );
}
