//! The simulated camera against forward kinematics and the operator path, replay round
//! trips, configuration errors and determinism.

use std::path::PathBuf;

use dapf_camera::{
    color_path, depth_path, read_depth_png, write_frame_png, CameraBuildError, CameraConfig,
    CameraConfigError, CameraSource, CameraStepError, FrameOut, NoiseConfig, Operator,
    OperatorConfig, ReplayConfig, ReplayOpenError, SimCamera, SourceKind, LABEL_OPERATOR,
    LABEL_WORKPIECE,
};
use dapf_kinematics::{builtin, forward_kinematics, Workspace};
use dapf_scene::{BufferSizeError, RobotBody, SceneObject, Shape, LABEL_ROBOT};
use nalgebra::Vector3;

type V3 = Vector3<f64>;

/// The arm reaching over the pick area, its wrist in full view of the default camera.
const Q: [f64; 6] = [-0.6, -1.2, 1.5, -1.9, -1.57, 0.0];

struct Frame {
    width: usize,
    depth: Vec<u16>,
    color: Vec<u8>,
    labels: Vec<u8>,
}

impl Frame {
    fn new(cfg: &CameraConfig) -> Self {
        let n = cfg.pixels();
        Self {
            width: cfg.width as usize,
            depth: vec![7; n],
            color: vec![7; 3 * n],
            labels: vec![7; n],
        }
    }

    fn out(&mut self) -> FrameOut<'_> {
        FrameOut {
            depth: &mut self.depth,
            color: &mut self.color,
            labels: Some(&mut self.labels),
        }
    }

    fn at(&self, u: usize, v: usize) -> (u16, u8, [u8; 3]) {
        let i = v * self.width + u;
        let c = &self.color[3 * i..3 * i + 3];
        (self.depth[i], self.labels[i], [c[0], c[1], c[2]])
    }
}

fn quiet() -> CameraConfig {
    CameraConfig {
        noise: NoiseConfig::off(),
        ..CameraConfig::default()
    }
}

/// Signed distance of `p` to a sphere or capsule (0 on its surface).
fn signed_distance(shape: &Shape, p: &V3) -> f64 {
    let (a, b, r) = match shape {
        Shape::Sphere(s) => (V3::from(s.center), V3::from(s.center), s.radius),
        Shape::Capsule(c) => (V3::from(c.a), V3::from(c.b), c.radius),
        Shape::Box(_) => panic!("no boxes here"),
    };
    let ab = b - a;
    let t = if ab.norm_squared() > 0.0 {
        ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm() - r
}

/// The base-frame point seen at pixel (u, v) of `frame`.
fn seen(camera: &dapf_depth_space::Camera, frame: &Frame, u: usize, v: usize) -> V3 {
    let z = f64::from(frame.at(u, v).0) * camera.depth_scale_m();
    camera.to_base(&camera.backproject(u as f64, v as f64, z))
}

#[test]
fn the_robot_is_drawn_where_fk_puts_it() {
    let model = builtin("ur10e").unwrap();
    let body = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    let cfg = quiet();
    let mut sim = SimCamera::new(&cfg, &model, &body).unwrap();
    let camera = *sim.camera();
    let mut frame = Frame::new(&cfg);
    let info = sim.step(0.0, Some(&Q), frame.out()).unwrap();
    assert!(info.robot_drawn);

    // The projected TCP shows the robot, at a depth within a capsule radius in front of it.
    let mut ws = Workspace::new(&model);
    forward_kinematics(&model, &mut ws, &Q).unwrap();
    let tcp_cam = camera.to_camera(&ws.tcp().translation.vector);
    let (u, v) = camera.project(&tcp_cam).unwrap();
    let (u, v) = (u.round() as usize, v.round() as usize);
    assert!(u < 640 && v < 480, "TCP projects to ({u}, {v})");
    let (d, label, bgr) = frame.at(u, v);
    assert_eq!((label, bgr), (LABEL_ROBOT, cfg.robot.color_bgr));
    let z = f64::from(d) * 1e-3;
    assert!(
        z < tcp_cam.z && z > tcp_cam.z - 0.1,
        "depth {z} vs TCP at {}",
        tcp_cam.z
    );

    // Every robot pixel lies on the surface of the FK capsules (the union's signed distance,
    // the minimum over capsules, is 0 there), within the 0.5 mm depth rounding.
    let mut body = RobotBody::new(&model, &body, 0.0, cfg.robot.color_bgr).unwrap();
    let capsules: Vec<SceneObject> = body.update(&Q).to_vec();
    let mut robot_pixels = 0;
    for v in 0..480 {
        for u in 0..640 {
            if frame.at(u, v).1 != LABEL_ROBOT {
                continue;
            }
            robot_pixels += 1;
            let p = seen(&camera, &frame, u, v);
            let sd = capsules
                .iter()
                .map(|c| signed_distance(&c.shape, &p))
                .fold(f64::INFINITY, f64::min);
            assert!(
                sd.abs() < 1.5e-3,
                "pixel ({u}, {v}) is {sd} m off the robot surface"
            );
        }
    }
    assert!(robot_pixels > 2000, "only {robot_pixels} robot pixels");

    // Without a joint state the robot is not drawn.
    let info = sim.step(0.0, None, frame.out()).unwrap();
    assert!(!info.robot_drawn);
    assert!(!frame.labels.contains(&LABEL_ROBOT));
    // The default scene has its battery cells in view.
    assert!(frame.labels.contains(&LABEL_WORKPIECE));
}

#[test]
fn the_operator_follows_the_path() {
    let cfg = OperatorConfig::default();
    let mut op = Operator::new(&cfg).unwrap();
    let start = cfg.start_s;
    let path = cfg.path.clone();
    assert_eq!(op.position_at(0.0), Some(path[0].position));
    for w in &path {
        let p = op.position_at(start + w.t_s).unwrap();
        assert!((V3::from(p) - V3::from(w.position)).norm() < 1e-12);
    }
    let mid = op.position_at(start + path[1].t_s / 2.0).unwrap();
    assert!((mid[0] - (path[0].position[0] + path[1].position[0]) / 2.0).abs() < 1e-12);
    assert_eq!(op.position_at(start + 1e3), Some(path[3].position));
    // The person stands on the floor, 1.75 m tall, 0.65 m beside the place area.
    let stand_t = start + path[1].t_s + 1.0;
    let shapes = op.shapes_at(stand_t).to_vec();
    assert_eq!(shapes.len(), 2);
    let (Shape::Capsule(body), Shape::Sphere(head)) = (shapes[0].shape, shapes[1].shape) else {
        panic!("a person is a capsule and a sphere: {shapes:?}");
    };
    assert!((body.a[2] - body.radius - (-0.75)).abs() < 1e-12);
    assert!((head.center[2] + head.radius - (-0.75 + 1.75)).abs() < 1e-12);
    assert!((body.a[0] - (-0.45 - 0.65)).abs() < 1e-12);

    // Repeating paths wrap with the period of the last waypoint.
    let repeating = OperatorConfig {
        repeat: true,
        ..cfg.clone()
    };
    let rep = Operator::new(&repeating).unwrap();
    let period = path[3].t_s;
    let t = start + 1.3;
    let (a, b) = (
        rep.position_at(t + 2.0 * period).unwrap(),
        op.position_at(t).unwrap(),
    );
    assert!((V3::from(a) - V3::from(b)).norm() < 1e-9, "{a:?} vs {b:?}");

    // In the rendered frames: out of view at first, then green and where the path says.
    let model = builtin("ur10e").unwrap();
    let arm = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    let cam_cfg = quiet();
    let mut sim = SimCamera::new(&cam_cfg, &model, &arm).unwrap();
    let camera = *sim.camera();
    let mut frame = Frame::new(&cam_cfg);
    let _ = sim.step(0.0, None, frame.out()).unwrap();
    assert!(!frame.labels.contains(&LABEL_OPERATOR));
    let mut last_mean_u = f64::NEG_INFINITY;
    for k in 1..=4 {
        let t = start + path[1].t_s * f64::from(k) / 4.0;
        let _ = sim.step(t, None, frame.out()).unwrap();
        let (mut sum, mut count) = (0.0, 0);
        for (i, &l) in frame.labels.iter().enumerate() {
            if l == LABEL_OPERATOR {
                sum += (i % 640) as f64;
                count += 1;
            }
        }
        if count > 0 {
            // Walking in along +x, the person moves right in the image.
            let mean_u = sum / f64::from(count);
            assert!(
                mean_u > last_mean_u,
                "t = {t}: mean u {mean_u} after {last_mean_u}"
            );
            last_mean_u = mean_u;
        }
    }
    assert!(last_mean_u.is_finite(), "the person never came into view");
    let _ = sim.step(stand_t, None, frame.out()).unwrap();
    let chest = V3::new(body.a[0], body.a[1], (body.a[2] + body.b[2]) / 2.0);
    let (u, v) = camera.project(&camera.to_camera(&chest)).unwrap();
    let (u, v) = (u.round() as usize, v.round() as usize);
    assert_eq!(frame.at(u, v).1, LABEL_OPERATOR);
    assert_eq!(frame.at(u, v).2, [0, 255, 0]);
    let p = seen(&camera, &frame, u, v);
    assert!(signed_distance(&shapes[0].shape, &p).abs() < 1.5e-3);
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dapf-camera-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn replay_round_trip_is_byte_identical() {
    let model = builtin("ur10e").unwrap();
    let body = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    let dir = temp_dir("roundtrip");
    let mut cfg = CameraConfig::default();
    cfg.noise.dropout = 0.01;
    let mut sim = SimCamera::new(&cfg, &model, &body).unwrap();
    let mut recorded = Vec::new();
    for k in 0..3u64 {
        let mut f = Frame::new(&cfg);
        let _ = sim.step(5.0 + k as f64, Some(&Q), f.out()).unwrap();
        write_frame_png(&dir, k, cfg.width, cfg.height, &f.depth, Some(&f.color)).unwrap();
        recorded.push(f);
    }
    let replay_cfg = CameraConfig {
        source: SourceKind::Replay,
        replay: ReplayConfig {
            dir: dir.clone(),
            looping: true,
        },
        ..cfg.clone()
    };
    let mut source = CameraSource::new(&replay_cfg, &model, &body).unwrap();
    let mut f = Frame::new(&cfg);
    for k in 0..4 {
        let info = source.step(0.0, None, f.out()).unwrap();
        let want = &recorded[k % 3];
        assert_eq!(info.seq, k as u64);
        assert_eq!(info.source_index, (k % 3) as u64);
        assert!(f.depth == want.depth, "frame {k}: depth differs");
        assert!(f.color == want.color, "frame {k}: colour differs");
        assert!(f.labels.iter().all(|&l| l == 0));
    }
    // Without loop the fourth step fails.
    let mut once = CameraSource::new(
        &CameraConfig {
            replay: ReplayConfig {
                dir: dir.clone(),
                looping: false,
            },
            ..replay_cfg.clone()
        },
        &model,
        &body,
    )
    .unwrap();
    for _ in 0..3 {
        let _ = once.step(0.0, None, f.out()).unwrap();
    }
    assert!(matches!(
        once.step(0.0, None, f.out()),
        Err(CameraStepError::Exhausted { frames: 3 })
    ));
    // The depth loader reads what the recorder wrote, and refuses a colour file.
    let depth = read_depth_png(&depth_path(&dir, 2), cfg.width, cfg.height).unwrap();
    assert!(depth == recorded[2].depth);
    let err = read_depth_png(&color_path(&dir, 2), cfg.width, cfg.height).unwrap_err();
    assert!(err.path.ends_with("color_000002.png"));
    assert!(
        err.to_string()
            .contains("is RGB 8-bit, expected grey 16-bit"),
        "{err}"
    );

    // A missing colour file and a wrongly sized frame are refused, naming the file.
    std::fs::remove_file(dir.join("color_000001.png")).unwrap();
    let err = CameraSource::new(&replay_cfg, &model, &body).unwrap_err();
    assert!(err.to_string().contains("color_000001.png"), "{err}");
    let small = vec![1u16; 4 * 3];
    write_frame_png(&dir, 1, 4, 3, &small, None).unwrap();
    std::fs::remove_file(dir.join("color_000000.png")).unwrap();
    std::fs::remove_file(dir.join("color_000002.png")).unwrap();
    let err = CameraSource::new(&replay_cfg, &model, &body).unwrap_err();
    assert!(
        matches!(&err, CameraBuildError::Replay(ReplayOpenError::Format { path, .. })
            if path.ends_with("depth_000001.png")),
        "{err}"
    );
    assert!(err
        .to_string()
        .contains("is 4x3, camera.width x camera.height is 640x480"));
    let err = read_depth_png(&depth_path(&dir, 1), 640, 480).unwrap_err();
    assert!(
        err.to_string().contains("depth_000001.png: is 4x3"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

fn config_error(toml_text: &str) -> String {
    let cfg: CameraConfig = toml::from_str(toml_text).unwrap();
    let model = builtin("ur10e").unwrap();
    let body = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    SimCamera::new(&cfg, &model, &body).unwrap_err().to_string()
}

#[test]
fn config_errors_name_their_keys() {
    CameraConfig::default().validate().unwrap();
    assert_eq!(
        toml::from_str::<CameraConfig>("").unwrap(),
        CameraConfig::default()
    );
    assert_eq!(
        config_error("rate_hz = 100.0"),
        "camera.rate_hz = 100 outside [5, 60]"
    );
    assert_eq!(
        config_error("cx = 700.0"),
        "camera.cx = 700 outside [0, 640]"
    );
    assert_eq!(
        config_error("fy = -1.0"),
        "camera.fy = -1 must be finite and > 0"
    );
    assert!(config_error("rotation = [[1,0,0],[0,1,0],[0,0,-1]]").starts_with("camera.rotation"));
    assert_eq!(
        config_error("[noise]\ndropout = 2.0"),
        "camera.noise.dropout = 2 outside [0, 1]"
    );
    // The robot's geometry is [robot.body]'s now: the old keys are unknown here.
    let err = toml::from_str::<CameraConfig>("[robot]\nradii_m = [0.1, 0.1]").unwrap_err();
    assert!(err.to_string().contains("unknown field `radii_m`"), "{err}");
    assert_eq!(
        config_error(
            "[[objects]]\nshape = { box = { center = [0, 0, 0], size = [1, 1, 1] } }\n\
             [[objects]]\nshape = { sphere = { center = [0, 0, 0], radius = -1 } }"
        ),
        "camera.objects[1].shape: sphere.radius = -1 must be > 0"
    );
    assert_eq!(
        config_error(
            "[operator]\npath = [{ t_s = 0.0, position = [0, 0, 0] }, \
             { t_s = 0.0, position = [1, 0, 0] }]"
        ),
        "camera.operator.path[1].t_s = 0 must be greater than path[0].t_s = 0"
    );
    assert_eq!(
        config_error(
            "[operator]\nshape = { person = { height_m = 0.5, radius_m = 0.2, \
             head_radius_m = 0.11, floor_z_m = -0.75 } }"
        ),
        "camera.operator.shape.person.height_m = 0.5 must be at least \
         2·radius_m + 2·head_radius_m = 0.62"
    );
    assert_eq!(
        config_error("source = \"replay\""),
        "camera.replay.dir is empty but camera.source = \"replay\" needs it"
    );
    let unknown = toml::from_str::<CameraConfig>("[noise]\nsigma = 1.0").unwrap_err();
    assert!(
        unknown.to_string().contains("unknown field `sigma`"),
        "{unknown}"
    );
    let err = CameraConfig {
        rate_hz: f64::NAN,
        ..CameraConfig::default()
    }
    .validate()
    .unwrap_err();
    assert!(
        matches!(err, CameraConfigError::OutOfRange { ref key, .. } if key == "camera.rate_hz")
    );
}

#[test]
fn same_seed_same_frames() {
    let model = builtin("ur10e").unwrap();
    let body = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    let mut cfg = CameraConfig::default();
    cfg.noise.dropout = 0.02;
    cfg.noise.seed = 42;
    let run = |cfg: &CameraConfig| {
        let mut sim = SimCamera::new(cfg, &model, &body).unwrap();
        (0..3)
            .map(|k| {
                let mut f = Frame::new(cfg);
                let _ = sim
                    .step(f64::from(k) * 0.5 + 6.0, Some(&Q), f.out())
                    .unwrap();
                (f.depth, f.color)
            })
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(&cfg), run(&cfg));
    assert!(a == b, "same seed, different frames");
    let mut other = cfg.clone();
    other.noise.seed = 43;
    let c = run(&other);
    assert!(a[0].0 != c[0].0, "another seed gives the same noise");
    assert!(a[0].1 == c[0].1, "noise must not touch the colour image");
    // The noise stream continues: two frames of the same instant differ.
    let mut sim = SimCamera::new(&cfg, &model, &body).unwrap();
    let (mut f, mut g) = (Frame::new(&cfg), Frame::new(&cfg));
    let _ = sim.step(1.0, Some(&Q), f.out()).unwrap();
    let _ = sim.step(1.0, Some(&Q), g.out()).unwrap();
    assert!(f.depth != g.depth);
}

#[test]
fn quantisation_follows_the_stereo_model() {
    let model = builtin("ur10e").unwrap();
    let body = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    let cfg = CameraConfig {
        noise: NoiseConfig {
            subpixel_px: 0.08,
            baseline_m: 0.05,
            ..NoiseConfig::off()
        },
        ..CameraConfig::default()
    };
    let mut sim = SimCamera::new(&cfg, &model, &body).unwrap();
    let mut f = Frame::new(&cfg);
    let _ = sim.step(0.0, None, f.out()).unwrap();
    // The floor covers 4..6 m continuously; quantised, it reads a few levels Δz apart.
    let mut levels: Vec<u16> = f
        .depth
        .iter()
        .copied()
        .filter(|&d| (4000..5500).contains(&d))
        .collect();
    levels.sort_unstable();
    levels.dedup();
    assert!(levels.len() >= 5, "levels {levels:?}");
    for pair in levels.windows(2) {
        let z = f64::from(pair[0]) * 1e-3;
        let step_mm = z * z * 0.08 / (615.0 * 0.05) * 1e3;
        let gap = f64::from(pair[1] - pair[0]);
        assert!(
            gap > 0.9 * step_mm && gap < 1.2 * step_mm,
            "{pair:?}: gap {gap} vs {step_mm}"
        );
    }
}

#[test]
fn bad_inputs_are_refused() {
    let model = builtin("ur10e").unwrap();
    let body = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    let cfg = quiet();
    let mut sim = SimCamera::new(&cfg, &model, &body).unwrap();
    let mut f = Frame::new(&cfg);
    let mut short = vec![0u16; 10];
    let err = sim
        .step(0.0, None, FrameOut::new(&mut short, &mut f.color))
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "depth buffer has 10 elements, the 640x480 image needs 307200"
    );
    let mut color = vec![0u8; 640 * 480];
    let err = sim
        .step(0.0, None, FrameOut::new(&mut f.depth, &mut color))
        .unwrap_err();
    assert!(matches!(
        err,
        CameraStepError::BufferSize(BufferSizeError {
            buffer: "color",
            expected: 921_600,
            got: 307_200,
            ..
        })
    ));
    let err = sim.step(f64::NAN, None, f.out()).unwrap_err();
    assert!(matches!(
        err,
        CameraStepError::NotFinite { what: "t_s", .. }
    ));
    let mut q = Q;
    q[3] = f64::INFINITY;
    assert!(sim.step(0.0, Some(&q), f.out()).is_err());
}
