//! `dapf apf eval`: one APF step per JSON scene on stdin, the full step output on stdout.
//!
//! A scene gives the robot, the joint state, the controller, a camera and either obstacle
//! shapes (rendered into a depth image by the same renderer the simulated camera uses) or a
//! 16-bit PNG depth image. The controller persists from line to line (its pivoting state
//! sees successive lines as successive steps, 2 ms apart unless `t_ns` says otherwise).
//! The parameters are `[apf]`'s defaults, or with `-c FILE` that file's `[apf]`, with the
//! scene's `"params"` laid over them key by key.

use std::collections::HashMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use dapf_apf::{
    ApfController, ApfInput, ApfOutput, ApfSection, ControllerKind, DistanceField, ReferenceScan,
    Scene, TCP_LINK,
};
use dapf_depth_space::{Camera, DepthImage, DepthSpace, Intrinsics};
use dapf_scene::{RenderTarget, Renderer, SceneObject, Shape};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::input::each_stdin_line;
use crate::pose::PoseJson;

/// Arguments of `dapf apf`.
#[derive(Args, Debug)]
pub struct ApfArgs {
    #[command(subcommand)]
    command: ApfCommand,
}

#[derive(Subcommand, Debug)]
enum ApfCommand {
    /// Read one JSON scene per line on stdin and print the full step output.
    Eval(EvalArgs),
}

#[derive(Args, Debug)]
struct EvalArgs {
    /// One JSON object per line instead of text.
    #[arg(long)]
    json: bool,
    /// Use the plain full-ROI distance scan instead of the preprocessed depth space.
    #[arg(long)]
    reference: bool,
    /// A configuration whose `[apf]` the scenes' `"params"` are laid over (default: the
    /// `[apf]` defaults).
    #[arg(short = 'c', long = "config", value_name = "FILE")]
    config: Option<PathBuf>,
}

/// The `[apf]` of `file` (validated with the configuration) as JSON, or an empty object.
fn base_params(file: Option<&PathBuf>) -> Result<Value> {
    let Some(file) = file else {
        return Ok(Value::Object(Default::default()));
    };
    let config = dapf_config::Config::load(file, &dapf_scenario::SCHEMAS)?;
    let apf = dapf_config::apf::check(&config.sections)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    Ok(serde_json::to_value(apf)?)
}

/// `over` laid over `base`: objects merged key by key, anything else replaced.
fn lay_over(base: &mut Value, over: &Value) {
    match (base, over) {
        (Value::Object(base), Value::Object(over)) => {
            for (key, value) in over {
                match base.get_mut(key) {
                    Some(slot) => lay_over(slot, value),
                    None => {
                        base.insert(key.clone(), value.clone());
                    }
                }
            }
        }
        (base, over) => *base = over.clone(),
    }
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct CameraJson {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    pose: PoseJson,
    #[serde(default = "default_depth_scale")]
    depth_scale_m: f64,
}

fn default_depth_scale() -> f64 {
    0.001
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct SceneJson {
    #[serde(default = "default_robot")]
    robot: String,
    q: [f64; 6],
    #[serde(default)]
    dq: [f64; 6],
    controller: Option<ControllerKind>,
    camera: CameraJson,
    #[serde(default)]
    obstacles: Vec<Shape>,
    depth_png: Option<PathBuf>,
    #[serde(default)]
    scene_unknown: bool,
    t_ns: Option<u64>,
    #[serde(default)]
    params: Value,
}

fn default_robot() -> String {
    "ur10e".into()
}

#[derive(Serialize)]
struct CpJson {
    link: Value,
    position: [f64; 3],
    d_min: Option<f64>,
    f_obs: f64,
}

#[derive(Serialize)]
struct OutputJson {
    controller: ControllerKind,
    q_dot_rep: [f64; 6],
    q_dot_min: [f64; 6],
    q_dot_max: [f64; 6],
    f_act: f64,
    tcp_repulsion: [f64; 3],
    d_sing: [f64; 6],
    f_sing: [f64; 6],
    scene_unknown: bool,
    control_points: Vec<CpJson>,
}

impl OutputJson {
    fn from(o: &ApfOutput) -> Self {
        Self {
            controller: o.controller,
            q_dot_rep: o.q_dot_rep,
            q_dot_min: o.q_dot_min,
            q_dot_max: o.q_dot_max,
            f_act: o.f_act,
            tcp_repulsion: o.tcp_repulsion,
            d_sing: o.d_sing,
            f_sing: o.f_sing,
            scene_unknown: o.scene_unknown,
            control_points: o
                .control_points()
                .iter()
                .map(|c| CpJson {
                    link: if c.link == TCP_LINK {
                        Value::from("tcp")
                    } else {
                        Value::from(c.link)
                    },
                    position: c.position,
                    d_min: c.d_min.is_finite().then_some(c.d_min),
                    f_obs: c.f_obs,
                })
                .collect(),
        }
    }
}

/// Runs `dapf apf`.
pub fn run(args: ApfArgs) -> Result<ExitCode> {
    let ApfCommand::Eval(eval) = args.command;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut controllers: HashMap<String, ApfController> = HashMap::new();
    let mut result = ApfOutput::default();
    let mut space: Option<DepthSpace> = None;
    let base = base_params(eval.config.as_ref())?;
    let mut step = 0u64;
    each_stdin_line("scene", None, |source, line| {
        let n = step;
        step += 1;
        let scene: SceneJson =
            serde_json::from_str(line).with_context(|| format!("{source}: not a valid scene"))?;
        let mut params = base.clone();
        if !scene.params.is_null() {
            lay_over(&mut params, &scene.params);
        }
        let mut params: ApfSection =
            serde_json::from_value(params).with_context(|| format!("{source}: params"))?;
        if let Some(c) = scene.controller {
            params.controller = c;
        }
        params
            .validate(6)
            .with_context(|| format!("{source}: params"))?;
        let camera = camera(&scene.camera).with_context(|| format!("{source}: camera"))?;
        let depth = depth_image(&scene, &camera).with_context(|| source.to_owned())?;
        let image = DepthImage::new(
            camera.intrinsics().width,
            camera.intrinsics().height,
            &depth,
        )
        .context("depth image size")?;
        if !controllers.contains_key(&scene.robot) {
            let model = dapf_kinematics::builtin(&scene.robot)?;
            let body = dapf_kinematics::BodyModel::builtin(&scene.robot, &model)?;
            controllers.insert(
                scene.robot.clone(),
                ApfController::new(model, &body).with_context(|| format!("{source}: robot"))?,
            );
        }
        let controller = controllers.get_mut(&scene.robot).expect("inserted above");
        // One preprocessed depth space per image size, reused from line to line.
        let space = match &mut space {
            Some(s) if (s.width(), s.height()) == (image.width(), image.height()) => s,
            slot => slot.insert(DepthSpace::new(image.width(), image.height())?),
        };
        space.update(&camera, &image)?;
        let reference = ReferenceScan {
            camera: &camera,
            image: &image,
        };
        let field: &dyn DistanceField = if eval.reference { &reference } else { &*space };
        let input = ApfInput {
            t_ns: scene.t_ns.unwrap_or(n * 2_000_000),
            q: &scene.q,
            dq: &scene.dq,
            scene: if scene.scene_unknown {
                Scene::Unknown
            } else {
                Scene::Known { field, frame_ns: 0 }
            },
        };
        controller
            .step(&params, &input, &mut result)
            .with_context(|| source.to_owned())?;
        if eval.json {
            writeln!(
                out,
                "{}",
                serde_json::to_string(&OutputJson::from(&result))?
            )?;
        } else {
            write_text(&mut out, &result)?;
        }
        Ok(())
    })?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

fn camera(c: &CameraJson) -> Result<Camera> {
    let pose = c.pose.to_frame().context("camera pose")?;
    Ok(Camera::new(
        Intrinsics {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            width: c.width,
            height: c.height,
        },
        pose,
        c.depth_scale_m,
    )?)
}

fn depth_image(scene: &SceneJson, camera: &Camera) -> Result<Vec<u16>> {
    let (w, h) = (camera.intrinsics().width, camera.intrinsics().height);
    match &scene.depth_png {
        Some(path) => {
            if !scene.obstacles.is_empty() {
                bail!("give either \"obstacles\" or \"depth_png\", not both");
            }
            Ok(dapf_camera::read_depth_png(path, w, h)?)
        }
        None => {
            let objects: Vec<SceneObject> = scene
                .obstacles
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    s.validate()
                        .with_context(|| format!("obstacles[{i}]"))
                        .map(|()| SceneObject::new(*s, [0, 255, 0], 1))
                })
                .collect::<Result<_>>()?;
            let mut depth = vec![0u16; w as usize * h as usize];
            let mut renderer = Renderer::new(camera);
            renderer.render(
                &objects,
                RenderTarget {
                    depth: &mut depth,
                    color: None,
                    labels: None,
                },
            )?;
            Ok(depth)
        }
    }
}

fn write_text(out: &mut dyn Write, o: &ApfOutput) -> Result<()> {
    let v = |a: &[f64]| {
        a.iter()
            .map(|x| format!("{x:+.4}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    writeln!(
        out,
        "controller    {}{}",
        serde_json::to_value(o.controller)?.as_str().unwrap_or("?"),
        if o.scene_unknown {
            " (scene unknown)"
        } else {
            ""
        }
    )?;
    writeln!(out, "q_dot_rep     {} rad/s", v(&o.q_dot_rep))?;
    writeln!(out, "q_dot_min     {} rad/s", v(&o.q_dot_min))?;
    writeln!(out, "q_dot_max     {} rad/s", v(&o.q_dot_max))?;
    writeln!(
        out,
        "tcp_repulsion {} m/s   f_act {}",
        v(&o.tcp_repulsion),
        o.f_act
    )?;
    writeln!(out, "d_sing        {}", v(&o.d_sing))?;
    writeln!(out, "f_sing        {}", v(&o.f_sing))?;
    for c in o.control_points() {
        let link = if c.link == TCP_LINK {
            "tcp".to_string()
        } else {
            format!("link {}", c.link)
        };
        let d = if c.d_min.is_finite() {
            format!("{:.4} m", c.d_min)
        } else {
            "none within rho".into()
        };
        writeln!(
            out,
            "  {link:<7} {}  d_min {d}  f_obs {:.4}",
            v(&c.position),
            c.f_obs
        )?;
    }
    Ok(())
}
