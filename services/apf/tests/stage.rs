//! The apf stage: fresh frames are used, stale or missing ones make the scene unknown.

use dapf_apf::*;
use dapf_depth_space::{Camera, DepthImage};
use dapf_kinematics::{builtin, forward_kinematics, Workspace};
use dapf_scene::{RenderTarget, Renderer, SceneObject, Shape, Sphere};
use dapf_testkit::{front_view, mm_camera, VGA};

const Q: [f64; 6] = [0.3, -1.2, 1.4, -1.0, 1.2, 0.5];
const MS: u64 = 1_000_000;

fn camera() -> Camera {
    mm_camera(VGA, front_view(3.0))
}

/// A sphere 0.15 m from the TCP, seen by the camera.
fn frame(cam: &Camera) -> Vec<u16> {
    let m = builtin("ur10e").unwrap();
    let mut ws = Workspace::new(&m);
    forward_kinematics(&m, &mut ws, &Q).unwrap();
    let tcp = ws.tcp().translation.vector;
    let center = tcp + nalgebra::Vector3::new(-0.25, 0.0, 0.0);
    let mut depth = vec![0u16; 640 * 480];
    let sphere = SceneObject::new(
        Shape::Sphere(Sphere {
            center: center.into(),
            radius: 0.1,
        }),
        [0, 255, 0],
        1,
    );
    Renderer::new(cam)
        .render(&[sphere], RenderTarget::depth(&mut depth))
        .unwrap();
    depth
}

#[test]
fn a_fresh_frame_repels_a_stale_or_missing_one_makes_the_scene_unknown() {
    let cam = camera();
    let depth = frame(&cam);
    let image = DepthImage::new(640, 480, &depth).unwrap();
    let params = ApfSection::default(); // frame_timeout_ms = 150
    let mut stage = ApfStage::new(builtin("ur10e").unwrap(), &ur10e_body(), 640, 480).unwrap();
    let mut out = ApfOutput::default();
    let dq = [0.0; 6];

    // No frame yet: unknown.
    let s = stage.step(&params, 10 * MS, &Q, &dq, &mut out).unwrap();
    assert!(out.scene_unknown && s.frame.is_none() && s.frame_age_ns.is_none());
    let unknown_max = out.q_dot_max;

    let stamp = FrameStamp {
        seq: 7,
        camera_stamp_ns: 100 * MS,
        camera_seq: 3,
    };
    stage.update_frame(0, &cam, &image, stamp).unwrap();
    let s = stage.step(&params, 140 * MS, &Q, &dq, &mut out).unwrap();
    assert!(!out.scene_unknown);
    assert_eq!(s.frame, Some(stamp));
    assert_eq!(s.frame_age_ns, Some(40 * MS));
    let tcp = out.control_points().last().unwrap();
    assert!(tcp.d_min < 0.2 && tcp.f_obs > 0.5, "{tcp:?}");
    assert!(out.tcp_repulsion.iter().any(|v| v.abs() > 0.0));

    // At the timeout it still counts; just past it the scene is unknown again.
    let s = stage.step(&params, 250 * MS, &Q, &dq, &mut out).unwrap();
    assert!(!out.scene_unknown && s.frame.is_some());
    let s = stage
        .step(&params, 250 * MS + 1, &Q, &dq, &mut out)
        .unwrap();
    assert!(out.scene_unknown && s.frame.is_none());
    assert_eq!(s.frame_age_ns, Some(150 * MS + 1));
    assert_eq!(out.tcp_repulsion, [0.0; 3]);
    assert_eq!(out.q_dot_max, unknown_max);
    for j in 0..6 {
        assert!(out.q_dot_max[j] > 0.0 && out.q_dot_min[j] < 0.0);
    }
}

#[test]
fn a_frame_of_another_size_reallocates_and_a_bad_one_drops_the_scene() {
    let cam = camera();
    let depth = frame(&cam);
    let image = DepthImage::new(640, 480, &depth).unwrap();
    let mut stage = ApfStage::new(builtin("ur10e").unwrap(), &ur10e_body(), 320, 240).unwrap();
    let stamp = FrameStamp::default();
    stage.update_frame(0, &cam, &image, stamp).unwrap();
    assert_eq!(stage.frame(0), Some(stamp));
    // The camera says 640×480; a 320×240 image from it is refused, and the old frame goes.
    let small = vec![0u16; 320 * 240];
    let small = DepthImage::new(320, 240, &small).unwrap();
    assert!(stage.update_frame(0, &cam, &small, stamp).is_err());
    assert_eq!(stage.frame(0), None);
}

/// The UR10e's built-in body.
fn ur10e_body() -> dapf_kinematics::BodyModel {
    dapf_kinematics::BodyModel::builtin("ur10e", &builtin("ur10e").unwrap()).unwrap()
}

#[test]
fn cameras_drop_out_of_the_fusion_when_stale_and_the_scene_is_unknown_when_all_are() {
    let cam = camera();
    let near = frame(&cam);
    let near = DepthImage::new(640, 480, &near).unwrap();
    let empty = vec![0u16; 640 * 480];
    let empty = DepthImage::new(640, 480, &empty).unwrap();
    let params = ApfSection::default(); // frame_timeout_ms = 150
    let body = ur10e_body();
    let m = || builtin("ur10e").unwrap();
    for n in [0, MAX_CAMERAS + 1] {
        let sizes = vec![(640, 480); n];
        assert!(matches!(
            ApfStage::with_cameras(m(), &body, &sizes),
            Err(ApfStageBuildError::Cameras(k)) if k == n
        ));
    }
    let mut stage = ApfStage::with_cameras(m(), &body, &[(640, 480), (640, 480)]).unwrap();
    assert_eq!(stage.cameras(), 2);
    let mut out = ApfOutput::default();
    let dq = [0.0; 6];
    let stamp = |t_ms: u64, seq: u64| FrameStamp {
        seq,
        camera_stamp_ns: t_ms * MS,
        camera_seq: seq,
    };
    // Camera 0 sees the sphere near the TCP, camera 1 (the same view) sees it gone: the
    // larger bound wins, nothing repels.
    stage.update_frame(0, &cam, &near, stamp(100, 1)).unwrap();
    stage.update_frame(1, &cam, &empty, stamp(120, 1)).unwrap();
    let s = stage.step(&params, 200 * MS, &Q, &dq, &mut out).unwrap();
    assert_eq!(s.cameras_used, 0b11);
    assert_eq!(s.frame, Some(stamp(120, 1)), "the newest fresh frame");
    assert!(!out.scene_unknown);
    assert!(out.control_points().last().unwrap().d_min.is_infinite());
    // Camera 1 stale (older than 150 ms at 271 ms), camera 0 still fresh: camera 0 alone.
    stage.update_frame(0, &cam, &near, stamp(200, 2)).unwrap();
    let s = stage.step(&params, 271 * MS, &Q, &dq, &mut out).unwrap();
    assert_eq!(s.cameras_used, 0b01);
    assert_eq!(s.frame, Some(stamp(200, 2)));
    assert!(!out.scene_unknown);
    let tcp = out.control_points().last().unwrap();
    assert!(tcp.d_min < 0.2 && tcp.f_obs > 0.5, "{tcp:?}");
    // Both stale: unknown.
    let s = stage.step(&params, 351 * MS, &Q, &dq, &mut out).unwrap();
    assert_eq!(s.cameras_used, 0);
    assert!(out.scene_unknown && s.frame.is_none());
    assert_eq!(s.frame_age_ns, Some(151 * MS));
}
