//! Kinematics checked against independent computations: hand-known poses, an independent
//! DH product, finite differences, closed-form factors and the URDF description.

use std::f64::consts::{FRAC_PI_2, PI};

use dapf_kinematics::*;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Matrix6, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const UR10E_DH: [(f64, f64, f64); 6] = [
    (0.0, 0.1807, FRAC_PI_2),
    (-0.6127, 0.0, 0.0),
    (-0.57155, 0.0, 0.0),
    (0.0, 0.17415, FRAC_PI_2),
    (0.0, 0.11985, -FRAC_PI_2),
    (0.0, 0.11655, 0.0),
];

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(0x5eed)
}

fn random_q(rng: &mut ChaCha8Rng) -> [f64; 6] {
    std::array::from_fn(|_| rng.random_range(-PI..PI))
}

/// Independent DH forward kinematics with plain 4×4 matrices.
fn dh_fk(dh: &[(f64, f64, f64)], q: &[f64]) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    for (&(a, d, alpha), &th) in dh.iter().zip(q) {
        let (st, ct) = th.sin_cos();
        let (sa, ca) = alpha.sin_cos();
        t *= Matrix4::new(
            ct,
            -st * ca,
            st * sa,
            a * ct,
            st,
            ct * ca,
            -ct * sa,
            a * st,
            0.0,
            sa,
            ca,
            d,
            0.0,
            0.0,
            0.0,
            1.0,
        );
    }
    t
}

fn fk(model: &Model, ws: &mut Workspace, q: &[f64]) -> Frame {
    forward_kinematics(model, ws, q).unwrap();
    *ws.tcp()
}

fn pose_error(a: &Frame, b: &Frame) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        (a.rotation.matrix() - b.rotation.matrix()).abs().max(),
    )
}

#[test]
fn ur10e_zero_pose_matches_the_pendant() {
    // At q = 0 the UR10e's tool0 sits at (a2 + a3, −(d4 + d6), d1 − d5) with rotation
    // vector (π/2, 0, 0): the figures the teach pendant shows.
    let model = builtin("ur10e").unwrap();
    let mut ws = Workspace::new(&model);
    let t = fk(&model, &mut ws, &[0.0; 6]);
    let p = t.translation.vector;
    assert!(
        (p - Vector3::new(-1.18425, -0.2907, 0.06085)).norm() < 1e-12,
        "{p}"
    );
    let expected = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
    assert!((t.rotation.matrix() - expected).abs().max() < 1e-12);
}

#[test]
fn ur10e_upright_pose() {
    // q = [0, −π/2, 0, −π/2, 0, 0]: upper arm, forearm and wrist 2 stacked vertically
    // (a2, a3 < 0), d4 and d6 along −y: tool0 at (0, −(d4 + d6), d1 − a2 − a3 + d5),
    // pointing along −y.
    let model = builtin("ur10e").unwrap();
    let mut ws = Workspace::new(&model);
    let t = fk(
        &model,
        &mut ws,
        &[0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0],
    );
    let p = t.translation.vector;
    let expected = Vector3::new(0.0, -0.2907, 0.1807 + 0.6127 + 0.57155 + 0.11985);
    assert!((p - expected).norm() < 1e-12, "{p} vs {expected}");
    let z = t.rotation.matrix().column(2).into_owned();
    assert!((z - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12, "{z}");
}

/// Same joint angle modulo 2π.
fn same_angle(a: f64, b: f64, tol: f64) -> bool {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d) < tol
}

#[test]
fn fk_matches_an_independent_dh_product() {
    let mut rng = rng();
    for (name, dh) in [
        ("ur10e", UR10E_DH.to_vec()),
        (
            "ur5e",
            vec![
                (0.0, 0.1625, FRAC_PI_2),
                (-0.425, 0.0, 0.0),
                (-0.3922, 0.0, 0.0),
                (0.0, 0.1333, FRAC_PI_2),
                (0.0, 0.0997, -FRAC_PI_2),
                (0.0, 0.0996, 0.0),
            ],
        ),
    ] {
        let model = builtin(name).unwrap();
        let mut ws = Workspace::new(&model);
        for _ in 0..200 {
            let q = random_q(&mut rng);
            let t = fk(&model, &mut ws, &q);
            let r = dh_fk(&dh, &q);
            let err = (t.to_homogeneous() - r).abs().max();
            assert!(err < 1e-12, "{name} {q:?}: {err}");
        }
    }
}

#[test]
fn urdf_gives_the_same_results_as_the_builtin_dh_model() {
    let dh = builtin("ur10e").unwrap();
    let urdf = Model::from_urdf_file(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/robots/ur10e.urdf"),
        None,
    )
    .unwrap();
    assert_eq!(urdf.dof(), 6);
    let (dec_a, dec_b) = (
        DecoupledModel::new(&dh).unwrap(),
        DecoupledModel::new(&urdf).unwrap(),
    );
    assert!((dec_a.be_m() - dec_b.be_m()).abs() < 1e-9);
    assert!((dec_a.beta_rad() - dec_b.beta_rad()).abs() < 1e-9);
    let (mut wa, mut wb) = (Workspace::new(&dh), Workspace::new(&urdf));
    let (mut ja, mut jb) = (Matrix6::zeros(), Matrix6::zeros());
    let (mut sa, mut sb) = (IkSolutions::new(), IkSolutions::new());
    let mut rng = rng();
    for _ in 0..300 {
        let q = random_q(&mut rng);
        let (ta, tb) = (fk(&dh, &mut wa, &q), fk(&urdf, &mut wb, &q));
        let (dp, dr) = pose_error(&ta, &tb);
        assert!(dp < 1e-9 && dr < 1e-9, "{q:?}: {dp} {dr}");
        tcp_jacobian(&dh, &mut wa);
        tcp_jacobian(&urdf, &mut wb);
        assert!((wa.jacobian() - wb.jacobian()).abs().max() < 1e-9);
        let (da, db) = (dec_a.jacobian(&wa, &mut ja), dec_b.jacobian(&wb, &mut jb));
        assert!((ja - jb).abs().max() < 1e-9);
        assert!((da.det() - db.det()).abs() < 1e-9);
        let (fa, fb) = (dec_a.singularity(&wa), dec_b.singularity(&wb));
        for j in 0..6 {
            assert!((fa.d_sing[j] - fb.d_sing[j]).abs() < 1e-9);
        }
        // Near a singularity the IK branches merge and the URDF's 10-digit angles move them
        // by more than the comparison tolerance: compare the sets only where well-conditioned.
        let tcp_det = Matrix6::from_iterator(wa.jacobian().iter().copied()).determinant();
        if tcp_det.abs() < 1e-3 || da.det().abs() < 1e-3 {
            continue;
        }
        dec_a.inverse_kinematics(&dh, &ta, &mut sa).unwrap();
        dec_b.inverse_kinematics(&urdf, &ta, &mut sb).unwrap();
        assert_eq!(sa.as_slice().len(), sb.as_slice().len());
        for s in sa.as_slice() {
            assert!(
                sb.as_slice()
                    .iter()
                    .any(|t| s.iter().zip(t).all(|(x, y)| same_angle(*x, *y, 1e-6))),
                "{q:?}: {s:?} not in {:?}",
                sb.as_slice()
            );
        }
    }
}

/// Finite-difference Jacobian (linear rows from positions, angular rows from rotations).
fn fd_jacobian(
    model: &Model,
    q: &[f64; 6],
    point: impl Fn(&Workspace) -> Vector3<f64>,
) -> Matrix6<f64> {
    let h = 1e-7;
    let mut ws = Workspace::new(model);
    let mut j = Matrix6::zeros();
    for i in 0..6 {
        let (mut qp, mut qm) = (*q, *q);
        qp[i] += h;
        qm[i] -= h;
        forward_kinematics(model, &mut ws, &qp).unwrap();
        let (pp, rp) = (point(&ws), *ws.tcp().rotation.matrix());
        forward_kinematics(model, &mut ws, &qm).unwrap();
        let (pm, rm) = (point(&ws), *ws.tcp().rotation.matrix());
        let v = (pp - pm) / (2.0 * h);
        let dr = (rp - rm) / (2.0 * h);
        forward_kinematics(model, &mut ws, q).unwrap();
        let w = dr * ws.tcp().rotation.matrix().transpose();
        let omega = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&omega);
    }
    j
}

#[test]
fn jacobians_match_finite_differences() {
    let mut rng = rng();
    for name in ["ur10e", "ur3e", "supsi"] {
        let model = builtin(name).unwrap();
        let dec = DecoupledModel::new(&model).unwrap();
        let mut ws = Workspace::new(&model);
        let mut jd = Matrix6::zeros();
        for _ in 0..100 {
            let q = random_q(&mut rng);
            forward_kinematics(&model, &mut ws, &q).unwrap();
            tcp_jacobian(&model, &mut ws);
            let jt = Matrix6::from_iterator(ws.jacobian().iter().copied());
            let fd = fd_jacobian(&model, &q, |w| w.tcp().translation.vector);
            assert!((jt - fd).abs().max() < 1e-6, "{name} tcp {q:?}");
            let det = dec.jacobian(&ws, &mut jd);
            let fd_b = fd_jacobian(&model, &q, |w| dec.decoupling_point(w));
            assert!((jd - fd_b).abs().max() < 1e-6, "{name} decoupled {q:?}");
            // J12 = 0 exactly, |J| = |J11|·|J22| (eq. 4.12, 4.16).
            assert!(jd.fixed_view::<3, 3>(0, 3).iter().all(|&x| x == 0.0));
            assert!((jd.determinant() - det.det()).abs() < 1e-12);
        }
    }
}

#[test]
fn ur10e_factors_are_the_thesis_closed_forms() {
    // eq. 7.13–7.15 up to sign: f = sin q3, g = −sin q5, h ∝ a2 cos q2 + a3 cos(q2+q3),
    // with amplitude sqrt(a2² + a3² + 2 a2 a3 cos q3); |J11| = a2·a3·f·h.
    let (a2, a3) = (-0.6127f64, -0.57155f64);
    let model = builtin("ur10e").unwrap();
    let dec = DecoupledModel::new(&model).unwrap();
    assert!((dec.upper_arm_m() - a2.abs()).abs() < 1e-12);
    assert!((dec.forearm_m() - a3.abs()).abs() < 1e-12);
    assert!((dec.be_m() - 0.11985f64.hypot(0.11655)).abs() < 1e-12);
    let mut ws = Workspace::new(&model);
    let mut jd = Matrix6::zeros();
    let mut rng = rng();
    for _ in 0..1000 {
        let q = random_q(&mut rng);
        forward_kinematics(&model, &mut ws, &q).unwrap();
        let s = dec.singularity(&ws);
        let det = dec.jacobian(&ws, &mut jd);
        assert!((s.f_q3.abs() - q[2].sin().abs()).abs() < 1e-9);
        assert!((s.g_q5.abs() - q[4].sin().abs()).abs() < 1e-9);
        let h = a2 * q[1].cos() + a3 * (q[1] + q[2]).cos();
        assert!((s.h_q2q3.abs() - h.abs()).abs() < 1e-9);
        let amp = (a2 * a2 + a3 * a3 + 2.0 * a2 * a3 * q[2].cos()).sqrt();
        assert!((s.h_amplitude_m - amp).abs() < 1e-9);
        // The factorisation of the determinant.
        assert!(
            (s.det_j11 - det.det_j11).abs() < 1e-12,
            "{} {}",
            s.det_j11,
            det.det_j11
        );
        assert!((s.det_j22 - det.det_j22).abs() < 1e-12);
        assert!((det.det_j11.abs() - (a2 * a3 * q[2].sin() * h).abs()).abs() < 1e-9);
        // docs/equations.md: d_sing = |cos| for the sine factors, sqrt(1 − (h/A)²) for h.
        assert!((s.d_sing[2] - q[2].cos().abs()).abs() < 1e-9);
        assert!((s.d_sing[4] - q[4].cos().abs()).abs() < 1e-9);
        assert!((s.d_sing[1] - (1.0 - (h / amp).powi(2)).max(0.0).sqrt()).abs() < 1e-6);
        for j in [0, 3, 5] {
            assert_eq!(s.d_sing[j], 0.0);
        }
        assert!(s.d_sing.iter().all(|d| (0.0..=1.0).contains(d)));
    }
}

#[test]
fn supsi_factors_are_eq_7_20_to_7_22() {
    // f = −cos q3, g = −cos q5, h = a3·a4·(a4 cos(q2+q3) − a3 sin q2), all up to sign; our h
    // carries no a3·a4 factor, so h / (a4 cos(q2+q3) − a3 sin q2) must be one constant ±1.
    let (a3, a4) = (0.45f64, 0.40f64);
    let model = builtin("supsi").unwrap();
    let dec = DecoupledModel::new(&model).unwrap();
    assert!((dec.upper_arm_m() - a3).abs() < 1e-9);
    assert!((dec.forearm_m() - a4).abs() < 1e-9);
    let mut ws = Workspace::new(&model);
    let mut rng = rng();
    let mut ratio_sign = None;
    for _ in 0..1000 {
        let q = random_q(&mut rng);
        forward_kinematics(&model, &mut ws, &q).unwrap();
        let s = dec.singularity(&ws);
        assert!(
            (s.f_q3.abs() - q[2].cos().abs()).abs() < 1e-9,
            "{q:?} f {}",
            s.f_q3
        );
        assert!(
            (s.g_q5.abs() - q[4].cos().abs()).abs() < 1e-9,
            "{q:?} g {}",
            s.g_q5
        );
        let thesis_h = a4 * (q[1] + q[2]).cos() - a3 * q[1].sin();
        if thesis_h.abs() > 1e-3 {
            let ratio = s.h_q2q3 / thesis_h;
            assert!((ratio.abs() - 1.0).abs() < 1e-6, "{q:?} ratio {ratio}");
            let sign = ratio.signum();
            assert_eq!(*ratio_sign.get_or_insert(sign), sign);
        }
    }
}

#[test]
fn singularity_distance_gradient_matches_finite_differences() {
    let model = builtin("ur10e").unwrap();
    let dec = DecoupledModel::new(&model).unwrap();
    let mut ws = Workspace::new(&model);
    let mut rng = rng();
    let h = 1e-7;
    for _ in 0..200 {
        let q = random_q(&mut rng);
        forward_kinematics(&model, &mut ws, &q).unwrap();
        let s = dec.singularity(&ws);
        for j in [1, 2, 4] {
            if s.d_sing[j] < 1e-3 || s.d_sing[j] > 1.0 - 1e-3 {
                continue;
            }
            let (mut qp, mut qm) = (q, q);
            qp[j] += h;
            qm[j] -= h;
            forward_kinematics(&model, &mut ws, &qp).unwrap();
            let dp = dec.singularity(&ws).d_sing[j];
            forward_kinematics(&model, &mut ws, &qm).unwrap();
            let dm = dec.singularity(&ws).d_sing[j];
            let fd = (dp - dm) / (2.0 * h);
            assert!(
                (fd - s.d_sing_gradient[j]).abs() < 1e-5 * (1.0 + fd.abs()),
                "joint {j}: {fd} vs {}",
                s.d_sing_gradient[j]
            );
        }
    }
}

#[test]
fn ik_round_trip_on_ten_thousand_random_poses() {
    let mut rng = rng();
    for name in ["ur10e", "ur5e", "ur3e", "ur16e", "supsi"] {
        let model = builtin(name).unwrap();
        let dec = DecoupledModel::new(&model).unwrap();
        let mut ws = Workspace::new(&model);
        let mut check = Workspace::new(&model);
        let mut sols = IkSolutions::new();
        let n = if name == "ur10e" { 10_000 } else { 1_000 };
        let mut eight = 0;
        for _ in 0..n {
            let q = random_q(&mut rng);
            let target = fk(&model, &mut ws, &q);
            dec.inverse_kinematics(&model, &target, &mut sols)
                .unwrap_or_else(|e| panic!("{name} {q:?}: {e}"));
            assert!(!sols.as_slice().is_empty());
            if sols.as_slice().len() == 8 {
                eight += 1;
            }
            // Every solution verified here by an independent FK call.
            for s in sols.as_slice() {
                let t = fk(&model, &mut check, s);
                let (dp, dr) = pose_error(&t, &target);
                assert!(dp < 1e-6 && dr < 1e-6, "{name} {s:?}: {dp} {dr}");
                for (j, v) in s.iter().enumerate() {
                    assert!(model.joints()[j].limits.contains(*v));
                }
            }
            // The configuration the pose came from is among them (modulo 2π).
            let found = sols
                .as_slice()
                .iter()
                .any(|s| s.iter().zip(&q).all(|(a, b)| same_angle(*a, *b, 1e-5)));
            assert!(found, "{name}: {q:?} not among {:?}", sols.as_slice());
        }
        // Most random poses keep all eight branches within reach (flipping the shoulder or
        // the wrist moves B, so near the edge of the workspace some branches drop out).
        assert!(
            eight as f64 > 0.6 * n as f64,
            "{name}: only {eight}/{n} with 8"
        );
    }
}

#[test]
fn an_offset_tool_keeps_the_decoupled_model_and_its_ik() {
    // A gripper off the flange axis and tilted (issue 16 item 1): the decoupled model
    // belongs to the flange, so B, |BE| and β do not change, and the IK solves through it.
    let tool = Frame::from_parts(
        nalgebra::Translation3::new(0.1, -0.04, 0.2),
        nalgebra::Rotation3::from_euler_angles(0.3, std::f64::consts::FRAC_PI_6, -1.1),
    );
    let mut rng = rng();
    for name in ["ur10e", "supsi"] {
        let flange = builtin(name).unwrap();
        let model = flange.clone().with_tool(tool);
        let bare = DecoupledModel::new(&flange).unwrap();
        let dec = DecoupledModel::new(&model).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((dec.be_m(), dec.beta_rad()), (bare.be_m(), bare.beta_rad()));
        let (mut ws, mut wf) = (Workspace::new(&model), Workspace::new(&flange));
        let mut check = Workspace::new(&model);
        let mut sols = IkSolutions::new();
        for _ in 0..1000 {
            let q = random_q(&mut rng);
            let target = fk(&model, &mut ws, &q);
            // The TCP is the flange followed by the tool.
            let (dp, dr) = pose_error(&target, &(fk(&flange, &mut wf, &q) * tool));
            assert!(dp < 1e-12 && dr < 1e-12);
            assert_eq!(dec.decoupling_point(&ws), bare.decoupling_point(&wf));
            dec.inverse_kinematics(&model, &target, &mut sols)
                .unwrap_or_else(|e| panic!("{name} {q:?}: {e}"));
            for s in sols.as_slice() {
                let (dp, dr) = pose_error(&fk(&model, &mut check, s), &target);
                assert!(dp < 1e-6 && dr < 1e-6, "{name} {s:?}: {dp} {dr}");
            }
            let found = sols
                .as_slice()
                .iter()
                .any(|s| s.iter().zip(&q).all(|(a, b)| same_angle(*a, *b, 1e-5)));
            assert!(found, "{name}: {q:?} not among {:?}", sols.as_slice());
        }
    }
}

#[test]
fn check_q_limits_names_the_joint_and_hints_at_degrees() {
    let model = builtin("ur10e").unwrap();
    let tau = 2.0 * PI;
    assert_eq!(
        check_q_limits(&model, &[0.3, -1.2, 1.4, -1.0, 1.2, 0.5]),
        Ok(())
    );
    // 2π printed with 5 decimals passes; a hair beyond the tolerance does not.
    let printed = (tau * 1e5).round() / 1e5;
    assert_eq!(
        check_q_limits(&model, &[printed, 0.0, 0.0, 0.0, 0.0, 0.0]),
        Ok(())
    );
    let e = check_q_limits(&model, &[0.0, tau + 2e-4, 0.0, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(e, FkError::OutOfLimits { index: 1, .. }), "{e}");
    assert!(!e.to_string().contains("radians expected"), "{e}");
    // −90 (degrees by mistake) is refused with the hint.
    let e = check_q_limits(&model, &[0.0, -90.0, 90.0, 0.0, 0.0, 0.0]).unwrap_err();
    let joint = &model.joints()[1].name;
    assert_eq!(
        e.to_string(),
        format!(
            "q[1] (joint '{joint}') = -90 rad lies outside its limits [-6.283185, 6.283185] \
             rad; radians expected (-90 degrees would be -1.570796 rad)"
        )
    );
    assert!(matches!(
        check_q_limits(&model, &[0.0; 5]),
        Err(FkError::WrongLength { .. })
    ));
}

#[test]
fn ik_rejects_unreachable_and_invalid_poses() {
    let model = builtin("ur10e").unwrap();
    let dec = DecoupledModel::new(&model).unwrap();
    let mut sols = IkSolutions::new();
    let far = Frame::translation(3.0, 0.0, 0.5);
    let e = dec.inverse_kinematics(&model, &far, &mut sols).unwrap_err();
    assert!(matches!(e, IkError::OutOfReach { .. }), "{e}");
    assert!(sols.as_slice().is_empty());
    let axis = Frame::translation(0.0, 0.0, 0.5);
    let e = dec
        .inverse_kinematics(&model, &axis, &mut sols)
        .unwrap_err();
    assert!(matches!(e, IkError::InsideShoulderOffset { .. }), "{e}");
    let nan = Frame::translation(f64::NAN, 0.0, 0.5);
    assert_eq!(
        dec.inverse_kinematics(&model, &nan, &mut sols),
        Err(IkError::NonFinite)
    );
    let mut skew = Frame::translation(0.5, 0.2, 0.5);
    skew.rotation = nalgebra::Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0,
    ));
    assert!(matches!(
        dec.inverse_kinematics(&model, &skew, &mut sols),
        Err(IkError::NotARotation { .. })
    ));
}

#[test]
fn fk_rejects_bad_input() {
    let model = builtin("ur10e").unwrap();
    let mut ws = Workspace::new(&model);
    assert_eq!(
        forward_kinematics(&model, &mut ws, &[0.0; 5]),
        Err(FkError::WrongLength {
            expected: 6,
            got: 5
        })
    );
    let e = forward_kinematics(&model, &mut ws, &[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(e, FkError::NonFinite { index: 2, .. }));
    assert!(builtin("ur99").unwrap_err().to_string().contains("ur10e"));
}

#[test]
fn wdls_matches_an_svd_reference_and_damps_only_near_singularity() {
    let model = builtin("ur10e").unwrap();
    let mut ws = Workspace::new(&model);
    let mut solver = Wdls::new(6);
    let params = WdlsParams::default();
    let wq = [1.0, 2.0, 1.5, 0.5, 1.0, 3.0];
    let wx = [1.0, 1.0, 1.0, 0.2, 0.3, 0.4];
    let mut rng = rng();
    let mut damped = 0;
    for k in 0..400 {
        let mut q = random_q(&mut rng);
        if k % 4 == 0 {
            q[4] = 1e-3; // near the wrist singularity
        }
        forward_kinematics(&model, &mut ws, &q).unwrap();
        tcp_jacobian(&model, &mut ws);
        let xd = Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let mut qd = [0.0; 6];
        let rep = solver.solve(ws.jacobian(), &wq, &wx, &params, &xd, &mut qd);
        // Reference: SVD of Ĵ = Wx^½ J Wq^-½ with the same damping rule.
        let j = DMatrix::from_fn(6, 6, |r, c| {
            ws.jacobian()[(r, c)] * wx[r].sqrt() / wq[c].sqrt()
        });
        let svd = j.clone().svd(true, true);
        let smin = svd.singular_values.min();
        assert!((smin - rep.sigma_min).abs() < 1e-9);
        let eps = params.singular_value_threshold;
        let l2 = if smin < eps {
            (1.0 - (smin / eps).powi(2)) * params.max_damping.powi(2)
        } else {
            0.0
        };
        if l2 > 0.0 {
            damped += 1;
        }
        let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
        let xw = DVector::from_fn(6, |r, _| xd[r] * wx[r].sqrt());
        let mut qw = DVector::zeros(6);
        for i in 0..6 {
            let s = svd.singular_values[i];
            qw += vt.row(i).transpose() * (s / (s * s + l2) * u.column(i).dot(&xw));
        }
        for c in 0..6 {
            let reference = qw[c] / wq[c].sqrt();
            assert!(
                (reference - qd[c]).abs() < 1e-6 * (1.0 + reference.abs()),
                "{k} {c}"
            );
        }
        if l2 == 0.0 {
            // Undamped: an exact inverse.
            let back = ws.jacobian() * DVector::from_column_slice(&qd);
            assert!(
                (back - DVector::from_column_slice(xd.as_slice()))
                    .abs()
                    .max()
                    < 1e-8
            );
        }
    }
    assert!(
        damped > 50,
        "the near-singular cases must be damped ({damped})"
    );
}

#[test]
fn study_reproduces_tables_8_1_to_8_3() {
    let model = builtin("ur10e").unwrap();
    let dec = DecoupledModel::new(&model).unwrap();
    let cfg = StudyConfig {
        samples: 2000,
        s0: 1e-3,
        seed: 7,
    };
    let r = singularity_study(&model, &dec, &cfg).unwrap();
    // f and g are structural: every model sees them (Tables 8.1, 8.2).
    for set in [&r.f, &r.g] {
        assert_eq!(set.decoupled.singular_pct, 100.0);
        assert_eq!(set.tcp.singular_pct, 100.0);
        assert!(set.decoupled.max.abs() < 1e-12 && set.decoupled.min.abs() < 1e-12);
    }
    // h is a model singularity: the decoupled model sees all, the TCP model few (Table 8.3).
    assert_eq!(r.h.decoupled.singular_pct, 100.0);
    assert!(r.h.tcp.singular_pct < 20.0, "{}", r.h.tcp.singular_pct);
    assert!(r.h.tcp.std > 1e-3);
    assert_eq!(
        r,
        singularity_study(&model, &dec, &cfg).unwrap(),
        "same seed, same report"
    );
    assert!(singularity_study(&model, &dec, &StudyConfig { samples: 0, ..cfg }).is_err());
    assert!(singularity_study(
        &model,
        &dec,
        &StudyConfig {
            s0: f64::NAN,
            ..cfg
        }
    )
    .is_err());
}
