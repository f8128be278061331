//! Frames announced on the event service beside their frame service: a waiter wakes on an
//! announcement (of one service, or of any of several), takes it, and blocks again; a
//! stage run by the real runtime with [`Stage::wake_on`] steps on each announcement,
//! five times within its first period.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::thread;
use std::time::{Duration, Instant};

use dapf_runtime::{
    remove_instance_segment, request_shutdown, Cycle, FrameNotifier, FrameWaiter, Runtime,
    RuntimeOptions, Stage, StageError,
};
use dapf_testkit::IsolatedIox;

const WATCHDOG: Duration = Duration::from_secs(20);

#[test]
fn an_announcement_wakes_the_waiters_of_its_service_once() {
    let iox = IsolatedIox::new("wake");
    let node = iox.node();
    let depth = FrameNotifier::new(&node, "camera/depth").unwrap();
    let obstacles = FrameNotifier::new(&node, "scene/obstacles").unwrap();
    let one = FrameWaiter::new(&node, &["camera/depth"]).unwrap();
    let both = FrameWaiter::new(&node, &["camera/depth", "scene/obstacles"]).unwrap();
    let short = Duration::from_millis(2);
    assert!(!one.wait(short), "nothing announced yet");
    assert!(!both.wait(short), "nothing announced yet");
    // A wait shorter than a socket's microsecond (a zero timeout there blocks for ever)
    // only looks.
    for waiter in [&one, &both] {
        assert!(!waiter.wait(Duration::from_nanos(500)));
        assert!(!waiter.wait(Duration::ZERO));
    }
    depth.notify().unwrap();
    assert!(one.wait(Duration::from_nanos(1)), "a pending announcement");
    assert!(both.wait(Duration::ZERO), "a pending announcement");

    depth.notify().unwrap();
    // Pending: the wait returns at once rather than after the watchdog.
    assert!(one.wait(WATCHDOG));
    assert!(!one.wait(short), "the announcement was taken");
    assert!(both.wait(WATCHDOG));
    assert!(!both.wait(short), "the announcement was taken");

    obstacles.notify().unwrap();
    assert!(!one.wait(short), "another service's announcement");
    assert!(both.wait(WATCHDOG));
    assert!(!both.wait(short));

    // Two announcements before a wait wake it once.
    depth.notify().unwrap();
    depth.notify().unwrap();
    assert!(one.wait(WATCHDOG));
    assert!(!one.wait(short));
}

/// Its period: the announcements come far faster, so each further cycle is a wake-up
/// (the shutdown waits for one period, as for every stage).
const PERIOD: Duration = Duration::from_secs(10);

/// Counts its cycles.
struct Woken {
    steps: Arc<AtomicU64>,
}

impl Stage for Woken {
    fn period_ns(&self) -> u64 {
        PERIOD.as_nanos() as u64
    }

    fn wake_on(&self) -> Vec<String> {
        vec!["camera/depth".to_owned()]
    }

    fn step(&mut self, _: &mut Cycle<'_>) -> Result<(), StageError> {
        self.steps.fetch_add(1, Ordering::SeqCst);
        Ok(())
    }
}

#[test]
fn a_stage_steps_on_each_announced_frame() {
    let iox = IsolatedIox::new("wake_run");
    let steps = Arc::new(AtomicU64::new(0));
    let (tx, rx) = mpsc::channel();
    let announcer = {
        let (config, steps) = (iox.config.clone(), steps.clone());
        thread::spawn(move || {
            let result = (|| {
                let node =
                    dapf_runtime::create_node("announcer", &config).map_err(|e| e.to_string())?;
                let notifier =
                    FrameNotifier::new(&node, "camera/depth").map_err(|e| e.to_string())?;
                let wait_for = |n: u64| {
                    let start = Instant::now();
                    while steps.load(Ordering::SeqCst) < n {
                        if start.elapsed() > WATCHDOG {
                            return Err(format!("{n} steps not reached: {steps:?}"));
                        }
                        thread::sleep(Duration::from_millis(1));
                    }
                    Ok(())
                };
                // The first cycle runs at once; then one per announcement.
                wait_for(1)?;
                let first = Instant::now();
                for n in 2..=6 {
                    // Until the stage listens, an announcement may go unheard: repeat it.
                    let start = Instant::now();
                    while steps.load(Ordering::SeqCst) < n && start.elapsed() < WATCHDOG {
                        notifier.notify().map_err(|e| e.to_string())?;
                        thread::sleep(Duration::from_millis(50));
                    }
                    wait_for(n)?;
                }
                // Six cycles before the second periodic one: woken by announcements.
                if first.elapsed() >= PERIOD {
                    return Err(format!("the wake-ups took {:?}", first.elapsed()));
                }
                Ok::<_, String>(steps.load(Ordering::SeqCst))
            })();
            request_shutdown();
            let _ = tx.send(result);
        })
    };
    let mut options = RuntimeOptions::new("woken");
    options.iceoryx2_prefix = iox.prefix.clone();
    let mut runtime = Runtime::new(options).expect("runtime");
    let mut stage = Woken {
        steps: steps.clone(),
    };
    runtime.run(&mut stage).expect("run");
    drop(runtime);
    let result = rx
        .recv_timeout(WATCHDOG * 8 + PERIOD)
        .expect("announcer report");
    announcer.join().expect("announcer thread");
    let n = result.expect("announcer");
    assert!(n >= 6, "{n} steps");
    assert!(remove_instance_segment(&iox.config));
}
