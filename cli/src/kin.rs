//! `dapf kin`: forward and inverse kinematics, Jacobians, the singularity
//! characterisation and the robot's body from the command line.
//!
//! One configuration comes from `--q`, or many from standard input, one JSON array per
//! line; `ik` takes `--pose` or one pose object per line. With `--json` every input line
//! gives one JSON object on standard output.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use dapf_kinematics as kin;
use kin::{DecoupledModel, Frame, IkSolutions, Model, Workspace};

use crate::exit::{fail, BAD_INPUT};
use crate::input::each_stdin_line;
use crate::pose::{PoseJson, POSE_FORMAT};
use nalgebra::{Matrix6, Vector3};
use serde::Serialize;

/// Arguments of `dapf kin`.
#[derive(Args, Debug)]
pub struct KinArgs {
    #[command(subcommand)]
    command: KinCommand,
}

#[derive(Subcommand, Debug)]
enum KinCommand {
    /// Forward kinematics: TCP pose and decoupling point.
    Fk(PerConfig),
    /// Inverse kinematics: every solution (up to 8) for a TCP pose.
    Ik(IkArgs),
    /// The decoupled or the conventional TCP Jacobian and its determinant.
    Jacobian(JacobianArgs),
    /// Singular factors f(q3), h(q2,q3), g(q5) and singularity distances.
    Singularity(PerConfig),
    /// The thesis's Tables 8.1–8.3: configurations on each singular set judged by both models.
    SingularityStudy(StudyArgs),
    /// The robot's body: each capsule and the APF control points, in the base frame.
    Body(BodyArgs),
}

#[derive(Args, Debug, Clone)]
struct RobotArgs {
    /// Built-in robot: ur3e, ur5e, ur10e, ur16e, supsi.
    #[arg(long, default_value = "ur10e", conflicts_with = "urdf")]
    robot: String,
    /// Read the robot from a URDF file instead.
    #[arg(long, value_name = "FILE")]
    urdf: Option<PathBuf>,
    /// Tip link of the URDF chain (default: tool0, else the only leaf).
    #[arg(long, value_name = "LINK", requires = "urdf")]
    tip: Option<String>,
    /// The tool: the TCP's offset from the flange, x,y,z[,roll,pitch,yaw] in m and rad
    /// (ZYX: R = Rz(yaw)·Ry(pitch)·Rx(roll)). Any offset and turn: the decoupled model
    /// belongs to the flange.
    #[arg(long, value_name = "X,Y,Z[,R,P,Y]", value_parser = parse_numbers, allow_hyphen_values = true)]
    tool: Option<Numbers>,
    /// One JSON object per input line instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct PerConfig {
    #[command(flatten)]
    robot: RobotArgs,
    /// Joint values in rad, comma-separated, within the joint limits; without it, JSON
    /// arrays are read from stdin.
    #[arg(long, value_name = "Q1,...,QN", value_parser = parse_numbers, allow_hyphen_values = true)]
    q: Option<Numbers>,
}

#[derive(Args, Debug)]
struct JacobianArgs {
    #[command(flatten)]
    config: PerConfig,
    /// Which Jacobian: the decoupled model's (velocity of B) or the conventional TCP one.
    #[arg(long, value_enum, default_value = "decoupled")]
    model: JacobianModel,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq)]
enum JacobianModel {
    Decoupled,
    Tcp,
}

#[derive(Args, Debug)]
struct BodyArgs {
    #[command(flatten)]
    config: PerConfig,
    /// Control points per link (`[apf.control_points] per_link`), comma-separated; default
    /// the `[apf]` default layout.
    #[arg(long, value_name = "N1,...,NN")]
    per_link: Option<String>,
    /// No control point at the TCP (`[apf.control_points] tcp = false`).
    #[arg(long)]
    no_tcp: bool,
    /// Print the chain and its body as a URDF (collision cylinders) instead; no --q.
    #[arg(long, conflicts_with = "q")]
    export_urdf: bool,
}

#[derive(Args, Debug)]
struct IkArgs {
    #[command(flatten)]
    robot: RobotArgs,
    /// Target TCP pose as JSON {"position":[x,y,z],"rotation":[[..],[..],[..]]} or
    /// {"position":[x,y,z],"rpy":[roll,pitch,yaw]}; a matrix within 1e-3 of orthonormal
    /// is replaced by the nearest rotation. Without it, one pose per line is read from
    /// stdin.
    #[arg(long, value_name = "JSON")]
    pose: Option<String>,
}

#[derive(Args, Debug)]
struct StudyArgs {
    #[command(flatten)]
    robot: RobotArgs,
    /// Configurations sampled on each singular set.
    #[arg(long, default_value_t = 10_000, allow_negative_numbers = true,
          value_parser = crate::input::whole(1, 100_000_000))]
    samples: u64,
    /// Threshold: |det J| <= s0 counts as singular (the thesis's Ψ, eq. 2.7); > 0.
    #[arg(long, default_value_t = 1e-4, allow_negative_numbers = true)]
    s0: f64,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true,
          value_parser = crate::input::whole(0, u64::MAX))]
    seed: u64,
}

/// The body of the robot `args` name: the URDF's collision shapes, or the built-in one.
fn load_body(args: &RobotArgs, model: &Model) -> Result<kin::BodyModel> {
    Ok(match &args.urdf {
        Some(path) => kin::BodyModel::from_urdf_file(path, model)?,
        None => kin::BodyModel::builtin(&args.robot, model)?,
    })
}

fn body(args: &BodyArgs, out: &mut dyn Write) -> Result<ExitCode> {
    let robot_args = &args.config.robot;
    let robot = Robot::load(robot_args)?;
    let body = load_body(robot_args, &robot.model)?;
    if args.export_urdf {
        write!(out, "{}", body.to_urdf(&robot.model))?;
        return Ok(ExitCode::SUCCESS);
    }
    let per_link: Vec<u8> = match &args.per_link {
        None => dapf_config::apf::ControlPointsSection::default().per_link,
        Some(list) => list
            .split(',')
            .map(|t| {
                t.trim().parse::<u8>().map_err(|_| {
                    anyhow::anyhow!("--per-link: '{}' is not a count 0..=255", t.trim())
                })
            })
            .collect::<Result<_>>()?,
    };
    if per_link.len() != robot.model.dof() {
        bail!(
            "--per-link: {} counts for {} links",
            per_link.len(),
            robot.model.dof()
        );
    }
    let total: usize = per_link.iter().map(|&n| usize::from(n)).sum::<usize>() + 1;
    let mut cps = vec![
        kin::ControlPoint {
            link: 0,
            local: Vector3::zeros(),
            radius_m: 0.0,
        };
        total
    ];
    let n = body.control_points(&per_link, !args.no_tcp, &mut cps);
    cps.truncate(n);
    let has_tcp = !args.no_tcp;
    per_config(&args.config, out, |r, ws, q, json, o| {
        body_at(r, &body, (&cps, has_tcp), ws, q, json, o)
    })
}

fn body_at(
    robot: &Robot,
    body: &kin::BodyModel,
    (cps, has_tcp): (&[kin::ControlPoint], bool),
    ws: &mut Workspace,
    q: &[f64],
    json: bool,
    out: &mut dyn Write,
) -> Result<()> {
    kin::forward_kinematics_unchecked(&robot.model, ws, q);
    let mut world = [kin::WorldCapsule::default(); kin::MAX_CAPSULES];
    let n = body.world_capsules(ws, &mut world);
    let frame_name = |f: kin::BodyFrame| match f {
        kin::BodyFrame::Base => "base".to_owned(),
        kin::BodyFrame::Link(i) => format!("link {i}"),
    };
    let mut jac = nalgebra::Matrix3xX::zeros(robot.model.dof());
    let points: Vec<(usize, bool, [f64; 3], f64)> = cps
        .iter()
        .enumerate()
        .map(|(k, &cp)| {
            let p = kin::control_point_jacobian(&robot.model, ws, cp, &mut jac);
            (cp.link, has_tcp && k + 1 == cps.len(), v3(&p), cp.radius_m)
        })
        .collect();
    if json {
        #[derive(Serialize)]
        struct CapsuleJson<'a> {
            name: &'a str,
            frame: String,
            a: [f64; 3],
            b: [f64; 3],
            radius_m: f64,
        }
        #[derive(Serialize)]
        struct PointJson {
            link: usize,
            tcp: bool,
            position: [f64; 3],
            radius_m: f64,
        }
        #[derive(Serialize)]
        struct BodyJson<'a> {
            q: &'a [f64],
            capsules: Vec<CapsuleJson<'a>>,
            control_points: Vec<PointJson>,
        }
        let line = serde_json::to_string(&BodyJson {
            q,
            capsules: body
                .capsules()
                .iter()
                .zip(&world[..n])
                .map(|(c, w)| CapsuleJson {
                    name: &c.name,
                    frame: frame_name(c.frame),
                    a: v3(&w.a),
                    b: v3(&w.b),
                    radius_m: w.radius_m,
                })
                .collect(),
            control_points: points
                .iter()
                .map(|&(link, tcp, position, radius_m)| PointJson {
                    link,
                    tcp,
                    position,
                    radius_m,
                })
                .collect(),
        })?;
        writeln!(out, "{line}")?;
    } else {
        writeln!(out, "q          {} rad", fmt_vec(q))?;
        writeln!(
            out,
            "{:<12}{:<8}{:<33}{:<33}radius m",
            "capsule", "frame", "a (base frame) m", "b (base frame) m"
        )?;
        for (c, w) in body.capsules().iter().zip(&world[..n]) {
            writeln!(
                out,
                "{:<12}{:<8}{}  {}  {:.5}",
                c.name,
                frame_name(c.frame),
                fmt_vec(&v3(&w.a)),
                fmt_vec(&v3(&w.b)),
                w.radius_m
            )?;
        }
        writeln!(
            out,
            "{:<20}{:<33}radius m",
            "control point", "position (base frame) m"
        )?;
        for &(link, tcp, p, r) in &points {
            let label = if tcp {
                format!("tcp (link {link})")
            } else {
                format!("link {link}")
            };
            writeln!(out, "{label:<20}{}  {r:.5}", fmt_vec(&p))?;
        }
    }
    Ok(())
}

/// A comma-separated list of finite numbers.
#[derive(Debug, Clone)]
struct Numbers(Vec<f64>);

fn parse_numbers(s: &str) -> Result<Numbers, String> {
    s.split(',')
        .map(|t| {
            let t = t.trim();
            let v: f64 = t.parse().map_err(|_| format!("'{t}' is not a number"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("'{t}' is not finite"))
            }
        })
        .collect::<Result<_, _>>()
        .map(Numbers)
}

/// The resolved robot: model, its decoupled model when it is UR-type.
struct Robot {
    model: Model,
    decoupled: std::result::Result<DecoupledModel, kin::DecoupleError>,
}

impl Robot {
    fn load(args: &RobotArgs) -> Result<Self> {
        let mut model = match &args.urdf {
            Some(path) => Model::from_urdf_file(path, args.tip.as_deref())?,
            None => kin::builtin(&args.robot)?,
        };
        if let Some(Numbers(t)) = &args.tool {
            let (xyz, rpy) = match t.len() {
                3 => ([t[0], t[1], t[2]], [0.0; 3]),
                6 => ([t[0], t[1], t[2]], [t[3], t[4], t[5]]),
                n => bail!("--tool: expected 3 or 6 numbers, got {n}"),
            };
            model = model.with_tool(kin::from_xyz_rpy(xyz, rpy));
        }
        let decoupled = DecoupledModel::new(&model);
        Ok(Self { model, decoupled })
    }

    fn decoupled(&self, what: &str) -> Result<&DecoupledModel> {
        self.decoupled.as_ref().map_err(|e| {
            anyhow::anyhow!(
                "{what} needs the decoupled model of '{}': {e}",
                self.model.name()
            )
        })
    }

    fn check_q(&self, q: &[f64], source: &str) -> Result<()> {
        kin::check_q_limits(&self.model, q)
            .with_context(|| format!("{source}: joint values for {}", self.model.name()))
    }
}

/// Runs `dapf kin`.
pub fn run(args: KinArgs) -> Result<ExitCode> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let code = match args.command {
        KinCommand::Fk(a) => per_config(&a, &mut out, fk)?,
        KinCommand::Singularity(a) => per_config(&a, &mut out, singularity)?,
        KinCommand::Jacobian(a) => {
            let model = a.model;
            per_config(&a.config, &mut out, move |r, ws, q, json, o| {
                jacobian(r, ws, q, json, model, o)
            })?
        }
        KinCommand::Ik(a) => ik(&a, &mut out)?,
        KinCommand::SingularityStudy(a) => study(&a, &mut out)?,
        KinCommand::Body(a) => body(&a, &mut out)?,
    };
    out.flush()?;
    Ok(code)
}

type Step<'a> = dyn FnMut(&Robot, &mut Workspace, &[f64], bool, &mut dyn Write) -> Result<()> + 'a;

fn per_config(
    args: &PerConfig,
    out: &mut dyn Write,
    mut step: impl FnMut(&Robot, &mut Workspace, &[f64], bool, &mut dyn Write) -> Result<()>,
) -> Result<ExitCode> {
    let robot = Robot::load(&args.robot)?;
    let mut ws = Workspace::new(&robot.model);
    let json = args.robot.json;
    let step: &mut Step = &mut step;
    match &args.q {
        Some(Numbers(q)) => {
            robot.check_q(q, "--q")?;
            step(&robot, &mut ws, q, json, out)?;
        }
        None => each_stdin_line("joint vector", Some("--q Q1,...,QN"), |source, line| {
            let q: Vec<f64> = serde_json::from_str(line)
                .with_context(|| format!("{source}: expected a JSON array of joint values"))?;
            robot.check_q(&q, source)?;
            step(&robot, &mut ws, &q, json, out)
        })?,
    }
    Ok(ExitCode::SUCCESS)
}

fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn fmt_vec(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:9.5}")).collect();
    format!("[{}]", parts.join(", "))
}

fn fk(robot: &Robot, ws: &mut Workspace, q: &[f64], json: bool, out: &mut dyn Write) -> Result<()> {
    kin::forward_kinematics_unchecked(&robot.model, ws, q);
    let tcp = PoseJson::from_frame(ws.tcp());
    let b = robot
        .decoupled
        .as_ref()
        .ok()
        .map(|d| v3(&d.decoupling_point(ws)));
    if json {
        #[derive(Serialize)]
        struct Fk<'a> {
            q: &'a [f64],
            tcp: PoseJson,
            decoupling_point: Option<[f64; 3]>,
        }
        let line = serde_json::to_string(&Fk {
            q,
            tcp,
            decoupling_point: b,
        })?;
        writeln!(out, "{line}")?;
    } else {
        let rpy = kin::roll_pitch_yaw(&ws.tcp().rotation);
        writeln!(out, "q          {} rad", fmt_vec(q))?;
        writeln!(out, "tcp        {} m", fmt_vec(&tcp.position))?;
        for (i, row) in tcp.rotation.iter().flatten().enumerate() {
            let label = if i == 0 { "rotation" } else { "" };
            writeln!(out, "{label:10} {}", fmt_vec(row))?;
        }
        writeln!(out, "rpy (ZYX)  {} rad", fmt_vec(&rpy))?;
        match (&robot.decoupled, b) {
            (Ok(d), Some(b)) => writeln!(
                out,
                "B          {} m   |BE| = {:.5} m, beta = {:.5} rad",
                fmt_vec(&b),
                d.be_m(),
                d.beta_rad()
            )?,
            (Err(e), _) => writeln!(out, "B          none: {e}")?,
            (Ok(_), None) => {}
        }
    }
    Ok(())
}

fn jacobian(
    robot: &Robot,
    ws: &mut Workspace,
    q: &[f64],
    json: bool,
    which: JacobianModel,
    out: &mut dyn Write,
) -> Result<()> {
    kin::forward_kinematics_unchecked(&robot.model, ws, q);
    let n = robot.model.dof();
    let (rows, det, extra): (Vec<Vec<f64>>, Option<f64>, Option<kin::DecoupledDet>) = match which {
        JacobianModel::Decoupled => {
            let d = robot.decoupled("the decoupled Jacobian")?;
            let mut j = Matrix6::zeros();
            let det = d.jacobian(ws, &mut j);
            let rows = (0..6)
                .map(|r| (0..6).map(|c| j[(r, c)]).collect())
                .collect();
            (rows, Some(det.det()), Some(det))
        }
        JacobianModel::Tcp => {
            kin::tcp_jacobian(&robot.model, ws);
            let j = ws.jacobian();
            let rows = (0..6)
                .map(|r| (0..n).map(|c| j[(r, c)]).collect())
                .collect();
            let det = (n == 6).then(|| Matrix6::from_iterator(j.iter().copied()).determinant());
            (rows, det, None)
        }
    };
    let model = match which {
        JacobianModel::Decoupled => "decoupled",
        JacobianModel::Tcp => "tcp",
    };
    if json {
        #[derive(Serialize)]
        struct Jac<'a> {
            q: &'a [f64],
            model: &'static str,
            matrix: Vec<Vec<f64>>,
            det: Option<f64>,
        }
        let line = serde_json::to_string(&Jac {
            q,
            model,
            matrix: rows,
            det,
        })?;
        writeln!(out, "{line}")?;
    } else {
        writeln!(out, "q     {} rad", fmt_vec(q))?;
        let what = if which == JacobianModel::Decoupled {
            "rows [vB; wE], base frame"
        } else {
            "rows [v; w] of the TCP, base frame"
        };
        writeln!(out, "J ({model}, {what})")?;
        for (label, row) in ["vx", "vy", "vz", "wx", "wy", "wz"].iter().zip(&rows) {
            writeln!(out, "  {label} {}", fmt_vec(row))?;
        }
        match (det, extra) {
            (Some(d), Some(x)) => writeln!(
                out,
                "det   {d:.6e} = |J11| {:.6e} x |J22| {:.6e}",
                x.det_j11, x.det_j22
            )?,
            (Some(d), None) => writeln!(out, "det   {d:.6e}")?,
            (None, _) => writeln!(out, "det   none ({n} joints: the Jacobian is not square)")?,
        }
    }
    Ok(())
}

fn singularity(
    robot: &Robot,
    ws: &mut Workspace,
    q: &[f64],
    json: bool,
    out: &mut dyn Write,
) -> Result<()> {
    let d = robot.decoupled("the singularity characterisation")?;
    kin::forward_kinematics_unchecked(&robot.model, ws, q);
    let s = d.singularity(ws);
    if json {
        #[derive(Serialize)]
        struct Factors {
            f_q3: f64,
            h_q2q3: f64,
            g_q5: f64,
        }
        #[derive(Serialize)]
        struct Sing<'a> {
            q: &'a [f64],
            factors: Factors,
            d_sing: [f64; 6],
            det_j11: f64,
            det_j22: f64,
        }
        let line = serde_json::to_string(&Sing {
            q,
            factors: Factors {
                f_q3: s.f_q3,
                h_q2q3: s.h_q2q3,
                g_q5: s.g_q5,
            },
            d_sing: s.d_sing,
            det_j11: s.det_j11,
            det_j22: s.det_j22,
        })?;
        writeln!(out, "{line}")?;
    } else {
        writeln!(out, "q        {} rad", fmt_vec(q))?;
        writeln!(out, "f(q3)    {:+.6}   (elbow; 0 = singular)", s.f_q3)?;
        writeln!(
            out,
            "h(q2,q3) {:+.6} m (shoulder, amplitude {:.6} m; 0 = singular)",
            s.h_q2q3, s.h_amplitude_m
        )?;
        writeln!(out, "g(q5)    {:+.6}   (wrist; 0 = singular)", s.g_q5)?;
        writeln!(
            out,
            "d_sing   {}   (1 = on the singular set)",
            fmt_vec(&s.d_sing)
        )?;
        writeln!(
            out,
            "|J|      {:.6e} = |J11| {:.6e} x |J22| {:.6e}",
            s.det_j11 * s.det_j22,
            s.det_j11,
            s.det_j22
        )?;
    }
    Ok(())
}

fn ik(args: &IkArgs, out: &mut dyn Write) -> Result<ExitCode> {
    let robot = Robot::load(&args.robot)?;
    let d = robot.decoupled("the closed-form IK")?;
    let mut sols = IkSolutions::new();
    let mut all_solved = true;
    let mut solve = |(pose, target): (PoseJson, Frame), out: &mut dyn Write| -> Result<()> {
        let result = d.inverse_kinematics(&robot.model, &target, &mut sols);
        let error = result.err().map(|e| e.to_string());
        all_solved &= error.is_none();
        if args.robot.json {
            #[derive(Serialize)]
            struct Ik<'a> {
                pose: PoseJson,
                solutions: &'a [[f64; 6]],
                #[serde(skip_serializing_if = "Option::is_none")]
                error: Option<String>,
            }
            let line = serde_json::to_string(&Ik {
                pose,
                solutions: sols.as_slice(),
                error,
            })?;
            writeln!(out, "{line}")?;
        } else {
            writeln!(out, "pose     {} m", fmt_vec(&pose.position))?;
            match error {
                Some(e) => writeln!(out, "  {e}")?,
                None => {
                    for (i, s) in sols.as_slice().iter().enumerate() {
                        writeln!(out, "  {}  {} rad", i + 1, fmt_vec(s))?;
                    }
                }
            }
        }
        Ok(())
    };
    // A pose that is not one is bad input (exit 2), not a pose without a solution (exit 1).
    let parse = |text: &str, source: &str| -> Result<(PoseJson, Frame)> {
        let p: PoseJson = serde_json::from_str(text)
            .with_context(|| format!("{source}: expected {POSE_FORMAT}"))?;
        let frame = p.to_frame().with_context(|| source.to_owned())?;
        Ok((p, frame))
    };
    match &args.pose {
        Some(text) => solve(parse(text, "--pose")?, out)?,
        None => each_stdin_line("pose", Some("--pose JSON"), |source, line| {
            solve(parse(line, source)?, out)
        })?,
    }
    Ok(if all_solved {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn study(args: &StudyArgs, out: &mut dyn Write) -> Result<ExitCode> {
    if !(args.s0.is_finite() && args.s0 > 0.0) {
        return Err(fail(
            BAD_INPUT,
            format!("--s0 = {}: must be a number > 0", args.s0),
        ));
    }
    let robot = Robot::load(&args.robot)?;
    let d = robot.decoupled("the singularity study")?;
    let cfg = kin::StudyConfig {
        samples: usize::try_from(args.samples)?,
        s0: args.s0,
        seed: args.seed,
    };
    let r = kin::singularity_study(&robot.model, d, &cfg)?;
    if args.robot.json {
        #[derive(Serialize)]
        struct Stats {
            singular_pct: f64,
            mean: f64,
            std: f64,
            max: f64,
            min: f64,
        }
        #[derive(Serialize)]
        struct Set {
            decoupled: Stats,
            tcp: Stats,
        }
        #[derive(Serialize)]
        struct Sets {
            f: Set,
            g: Set,
            h: Set,
        }
        #[derive(Serialize)]
        struct Study {
            s0: f64,
            samples: usize,
            sets: Sets,
        }
        let stats = |s: &kin::DetStats| Stats {
            singular_pct: s.singular_pct,
            mean: s.mean,
            std: s.std,
            max: s.max,
            min: s.min,
        };
        let set = |s: &kin::SetStudy| Set {
            decoupled: stats(&s.decoupled),
            tcp: stats(&s.tcp),
        };
        let line = serde_json::to_string(&Study {
            s0: r.s0,
            samples: r.samples,
            sets: Sets {
                f: set(&r.f),
                g: set(&r.g),
                h: set(&r.h),
            },
        })?;
        writeln!(out, "{line}")?;
    } else {
        writeln!(
            out,
            "singularity study of {}: {} samples per set, singular when |det J| <= {:e}",
            robot.model.name(),
            r.samples,
            r.s0
        )?;
        writeln!(
            out,
            "{:<22} {:<10} {:>10} {:>11} {:>11} {:>11} {:>11}",
            "set", "model", "singular%", "mean", "std", "max", "min"
        )?;
        for (name, s) in [
            ("f(q3) (Table 8.1)", &r.f),
            ("g(q5) (Table 8.2)", &r.g),
            ("h(q2,q3) (Table 8.3)", &r.h),
        ] {
            for (model, st) in [("decoupled", &s.decoupled), ("tcp", &s.tcp)] {
                writeln!(
                    out,
                    "{name:<22} {model:<10} {:>10.2} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e}",
                    st.singular_pct, st.mean, st.std, st.max, st.min
                )?;
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
