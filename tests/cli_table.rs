//! Every message names its cause: one table of `dapf` invocations as a new user makes them
//! (arguments, stdin, the exit code of the CLI's one table, a phrase the output must
//! contain), each run as the real binary; no output may hold a Debug dump.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// One row: arguments (`{tmp}` is the test's directory, `{root}` the repository), stdin,
/// the expected exit code, a phrase stdout or stderr must contain and one it must not
/// (empty: none).
struct Case {
    args: &'static str,
    stdin: &'static str,
    code: i32,
    phrase: &'static str,
    absent: &'static str,
}

const fn case(args: &'static str, stdin: &'static str, code: i32, phrase: &'static str) -> Case {
    Case {
        args,
        stdin,
        code,
        phrase,
        absent: "",
    }
}

/// Run from `{tmp}` (another directory than the repository's), not from the repository.
const ELSEWHERE: &str = "@elsewhere ";

const CASES: &[Case] = &[
    // The exit-code table.
    case("--help", "", 0, "3  nothing to talk to: no running instance"),
    case("--help", "", 0, "1  the answer is no"),
    // Item 3: URDF errors.
    case(
        "kin fk --urdf {tmp}/prismatic.urdf --q 0",
        "",
        2,
        "prismatic.urdf: joint 'slide' is prismatic",
    ),
    case(
        "kin fk --urdf {tmp}/missing.urdf --q 0",
        "",
        2,
        "missing.urdf: cannot read the URDF: No such file or directory",
    ),
    case(
        "kin fk --urdf {tmp}/cycle.urdf --q 0",
        "",
        2,
        "the joints form a cycle (no root link)",
    ),
    case(
        "kin ik --urdf {tmp}/planar.urdf --pose {\"position\":[0.5,0,0.5],\"rotation\":[[1,0,0],[0,1,0],[0,0,1]]}",
        "",
        2,
        "not a UR-type arm: it needs that joint 1 is perpendicular to joint 2",
    ),
    // Item 4: configuration errors at the key's own line and column.
    case(
        "config check {tmp}/unknown.toml",
        "",
        2,
        "unknown.toml:{next}:1: apf.bogus: unknown key (allowed: controller, rate_hz,",
    ),
    case(
        "config check -c {tmp}/unknown.toml",
        "",
        2,
        "unknown.toml:{next}:1: apf.bogus: unknown key",
    ),
    case(
        "config check {tmp}/type.toml",
        "",
        2,
        "type.toml:{rho}:1: apf.rho_m: invalid type: string \"far\" (allowed: f64)",
    ),
    case(
        "config check {tmp}/supervisor-type.toml",
        "",
        2,
        "supervisor-type.toml:15:1: supervisor.stop_timeout_ms: invalid type: string \"x\"",
    ),
    case(
        "config check {tmp}/duplicate.toml",
        "",
        2,
        "duplicate.toml:{next}:1: apf.rho_m: duplicate key",
    ),
    case(
        "config check {tmp}/cycle.toml",
        "",
        2,
        "cycle.toml:3:1: processes.a.depends_on: dependency cycle among a, b",
    ),
    case(
        "config check {tmp}/variant.toml",
        "",
        2,
        "variant.toml:3:1: processes.camera.restart: unknown variant \"sometimes\" (allowed: never, on-failure, always)",
    ),
    case(
        "config check {tmp}/above.toml",
        "",
        2,
        "above.toml:1:1: stray: a key above the first [table] belongs to no section",
    ),
    case(
        "config check {tmp}/range.toml",
        "",
        2,
        "range.toml:{rho}:1: apf.rho_m = -1: must be finite and > 0",
    ),
    case(
        "config check {tmp}/missing.toml",
        "",
        2,
        "missing.toml: cannot read: No such file or directory",
    ),
    case(
        "config check --json {tmp}/unknown.toml",
        "",
        2,
        "\"valid\":false",
    ),
    case(
        "config check --json -c {root}/config/default.toml",
        "",
        0,
        "\"valid\":true",
    ),
    case(
        "config check -c {root}/config/default.toml",
        "",
        0,
        "valid; processes in start order",
    ),
    case(
        "config check -c {root}/config/default.toml {root}/config/default.toml",
        "",
        2,
        "cannot be used with",
    ),
    // Item 5: a stage's start-up error, in its output file, is in `dapf logs`.
    case("logs apf -c {tmp}/instance.toml", "", 0, "apf: bad start-up"),
    // Item 6: the output directory is checked before anything is simulated.
    Case {
        args: "scenario holding --out /proc/dapf-out",
        stdin: "",
        code: 2,
        phrase: "/proc/dapf-out: cannot write there",
        absent: "written under",
    },
    Case {
        args: "scenario run {root}/examples/scenario/sphere_from_the_right.toml --out /proc/dapf-out",
        stdin: "",
        code: 2,
        phrase: "cannot write there",
        absent: "written under",
    },
    // Item 7: negative numbers name the allowed range.
    case(
        "scenario holding --seed -1",
        "",
        2,
        "must be a whole number in [0, 18446744073709551615]",
    ),
    case("scenario pickplace --cycles -3", "", 2, "-3 is not in 1..=1000"),
    case("scenario holding --jobs -2", "", 2, "-2 is not in 1..=64"),
    case("scenario holding --cameras -1", "", 2, "-1 is not in 1..=4"),
    case("ur check 127.0.0.1 --samples -5", "", 2, "-5 is not in 1..=100000"),
    case("ur sim --unlock-delay-s -1", "", 2, "--unlock-delay-s = -1: must be >= 0"),
    case(
        "camera record --out {tmp}/frames --frames -3",
        "",
        2,
        "must be a whole number in [1, 18446744073709551615]",
    ),
    case(
        "camera record --out {tmp}/frames --timeout-s -1",
        "",
        2,
        "--timeout-s = -1 must be > 0",
    ),
    case(
        "camera check --timeout-s -1",
        "",
        2,
        "--timeout-s = -1 must be > 0",
    ),
    case(
        "camera check --min-overlap -0.5",
        "",
        2,
        "--min-overlap = -0.5 must be within [0, 1]",
    ),
    case("record --seconds -1", "", 2, "--seconds = -1: must be > 0"),
    case("kin singularity-study --s0 -1", "", 2, "--s0 = -1: must be a number > 0"),
    case(
        "kin singularity-study --samples -5",
        "",
        2,
        "must be a whole number in [1, 100000000]",
    ),
    case(
        "kin singularity-study --seed -1",
        "",
        2,
        "must be a whole number in [0, 18446744073709551615]",
    ),
    // Item 8: from another directory, the default instance or a hint to pass -c.
    case(
        "@elsewhere status",
        "",
        3,
        "pass -c FILE with the instance's configuration",
    ),
    case(
        "@elsewhere logs",
        "",
        3,
        "pass -c FILE with the instance's configuration",
    ),
    // Item 9: stdin without a single object is an error, not a silent success.
    case("apf eval", "", 2, "stdin held no scene"),
    case("apf eval --json", "\n  \n", 2, "stdin held no scene"),
    case("kin fk", "", 2, "stdin held no joint vector"),
    case("kin jacobian --json", "\n", 2, "(or pass --q Q1,...,QN)"),
    case("kin ik", "", 2, "stdin held no pose"),
    case(
        "kin fk",
        "[0, -1.57, 1.57, 0, 0]\n",
        2,
        "stdin line 1",
    ),
    case(
        "apf eval",
        "{\"q\": [0, 0, 0, 0, 0, 0]}\n",
        2,
        "stdin line 1: not a valid scene",
    ),
    // Item 11: one exit code per situation; no instance is 3 everywhere.
    case("status -c {tmp}/instance.toml", "", 3, "no supervisor is running"),
    case("stop -c {tmp}/instance.toml", "", 3, "no supervisor is running"),
    case("reload -c {tmp}/instance.toml", "", 3, "no supervisor is running"),
    case(
        "camera record -c {tmp}/instance.toml --out {tmp}/frames",
        "",
        3,
        "no supervisor is running",
    ),
    case(
        "record -c {tmp}/instance.toml --seconds 1",
        "",
        3,
        "no supervisor is running",
    ),
    case(
        "record stop -c {tmp}/instance.toml",
        "",
        3,
        "no background recording is running",
    ),
    case("view -c {tmp}/instance.toml", "", 3, "no supervisor is running"),
    case("logs driver -c {tmp}/instance.toml", "", 3, "no log of driver"),
    case(
        "logs nosuch -c {tmp}/instance.toml",
        "",
        2,
        "no process \"nosuch\" in",
    ),
    case(
        "logs nosuch -c {tmp}/instance.toml",
        "",
        2,
        "(allowed: supervisor, ",
    ),
    case(
        "ur check 127.0.0.1 --rtde-port 1 --dashboard-port 1 --samples 1",
        "",
        3,
        "not reachable",
    ),
    // Item 12: -c and --json where a command reads a configuration or prints results.
    case(
        "status --json -c {tmp}/instance.toml",
        "",
        3,
        "{\"error\":\"no supervisor is running",
    ),
    case(
        "apf eval -c {tmp}/unknown.toml",
        "",
        2,
        "unknown.toml:{next}:1: apf.bogus: unknown key",
    ),
    case(
        "apf eval -c {tmp}/missing.toml",
        "",
        2,
        "missing.toml: cannot read",
    ),
    case("scenario --help", "", 0, "--json"),
    // The APF reads the tool of [task]: a process list without it would not restart on a
    // tool change.
    case(
        "config check {tmp}/no-task.toml",
        "",
        2,
        "processes.apf.sections: dapf-apf reads [task] too: add \"task\"",
    ),
    case(
        "kin ik --pose {\"position\":[0.5,0,0.5],\"rpy\":[0,0,0],\"frame\":\"tool\"}",
        "",
        2,
        "unknown field `frame`",
    ),
    // Item 13: the controller by its configuration name.
    case(
        "apf eval -c {root}/config/default.toml",
        "@scene",
        0,
        "controller    dapf",
    ),
    case(
        "apf eval -c {tmp}/dls.toml",
        "@scene",
        0,
        "controller    dls",
    ),
    case(
        "apf eval",
        "@grey-png",
        2,
        "grey.png: is grey 8-bit, expected grey 16-bit",
    ),
    // Bad arguments stay 2 and name the argument.
    case("scenario nosuch", "", 2, "expected one of"),
    case("record info {tmp}/missing.mcap", "", 2, "missing.mcap"),
];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run(dir: &Path, args: &[String], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dapf"))
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn dapf");
    // A command that fails before it reads stdin closes it: not an error here.
    let _ = child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes());
    child.wait_with_output().expect("dapf output")
}

fn joint(name: &str, kind: &str, parent: &str, child: &str, axis: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
           <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="{axis}"/>
           <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>"#
    )
}

fn links(names: &[&str]) -> String {
    names
        .iter()
        .map(|l| format!(r#"<link name="{l}"/>"#))
        .collect()
}

/// Writes the files the rows use into `tmp`; returns the line of `config/default.toml`
/// that the broken configurations break (`{rho}` in the phrases; `{next}` is the one after it).
fn write_files(tmp: &Path) -> usize {
    let write = |name: &str, text: &str| std::fs::write(tmp.join(name), text).expect(name);
    write(
        "prismatic.urdf",
        &format!(
            "<robot name='p'>{}{}</robot>",
            links(&["a", "b"]),
            joint("slide", "prismatic", "a", "b", "0 0 1")
        ),
    );
    write(
        "cycle.urdf",
        &format!(
            "<robot name='c'>{}{}{}</robot>",
            links(&["a", "b"]),
            joint("j1", "revolute", "a", "b", "0 0 1"),
            joint("j2", "revolute", "b", "a", "0 0 1")
        ),
    );
    let names = ["l0", "l1", "l2", "l3", "l4", "l5", "l6"];
    let chain: String = (0..6)
        .map(|i| {
            joint(
                &format!("j{i}"),
                "revolute",
                names[i],
                names[i + 1],
                "0 0 1",
            )
        })
        .collect();
    write(
        "planar.urdf",
        &format!("<robot name='planar'>{}{chain}</robot>", links(&names)),
    );
    let base = std::fs::read_to_string(root().join("config/default.toml")).expect("default");
    let rho = "rho_m = 0.4  ";
    let line = base
        .lines()
        .position(|l| l.starts_with(rho))
        .expect("config/default.toml sets apf.rho_m = 0.4")
        + 1;
    write(
        "unknown.toml",
        &base.replacen(rho, "rho_m = 0.4\nbogus = 1\n", 1),
    );
    write("type.toml", &base.replacen(rho, "rho_m = \"far\" ", 1));
    write("range.toml", &base.replacen(rho, "rho_m = -1 ", 1));
    write(
        "duplicate.toml",
        &base.replacen(rho, "rho_m = 0.4\nrho_m = 0.5\n", 1),
    );
    write(
        "dls.toml",
        &base.replacen("controller = \"dapf\"", "controller = \"dls\"", 1),
    );
    write(
        "supervisor-type.toml",
        &base.replacen("stop_timeout_ms = ", "stop_timeout_ms = \"x\" #", 1),
    );
    write(
        "cycle.toml",
        "[processes.a]\nbinary = \"x\"\ndepends_on = [\"b\"]\n[processes.b]\nbinary = \"x\"\ndepends_on = [\"a\"]\n",
    );
    write(
        "variant.toml",
        "[processes.camera]\nbinary = \"dapf-camera\"\nrestart = \"sometimes\"\n",
    );
    write("above.toml", "stray = 1\n[supervisor]\n");
    write(
        "no-task.toml",
        &base.replacen(
            "sections = [\"apf\", \"robot\", \"task\"]",
            "sections = [\"apf\", \"robot\"]",
            1,
        ),
    );
    let state = tmp.join("state");
    write(
        "instance.toml",
        &base
            .replacen(
                "state_dir = \"/tmp/dapf\"",
                &format!("state_dir = \"{}\"", state.display()),
                1,
            )
            .replacen(
                "iceoryx2_prefix = \"dapf_\"",
                &format!("iceoryx2_prefix = \"dapf_table{}_\"", std::process::id()),
                1,
            ),
    );
    let grey = std::fs::File::create(tmp.join("grey.png")).expect("grey.png");
    let mut encoder = png::Encoder::new(grey, 4, 4);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().expect("png header");
    writer.write_image_data(&[0; 16]).expect("png data");
    writer.finish().expect("png end");
    std::fs::create_dir_all(state.join("log")).expect("log dir");
    std::fs::write(
        state.join("log/apf.out"),
        "apf: bad start-up: no such camera\n",
    )
    .expect("apf.out");
    line
}

/// A Debug dump of a Rust value in what a user reads.
fn debug_dump(text: &str) -> Option<&'static str> {
    [
        "Isometry",
        "Some(",
        "Err(",
        "Ok(",
        "Os {",
        " { kind:",
        "Error {",
        "Grayscale",
        "Dapf",
        "\x1b[",
    ]
    .into_iter()
    .find(|needle| text.contains(needle))
}

#[test]
fn every_message_names_its_cause() {
    assert!(CASES.len() >= 40, "{} rows", CASES.len());
    let tmp = std::env::temp_dir().join(format!("dapf-cli-table-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).expect("tmp");
    let line = write_files(&tmp);
    let scene =
        std::fs::read_to_string(root().join("examples/scenes/no_obstacle.jsonl")).expect("scene");
    // The first scene, with its depth from an 8-bit PNG.
    let mut first: serde_json::Value =
        serde_json::from_str(scene.lines().next().expect("a scene")).expect("scene JSON");
    first["obstacles"] = serde_json::json!([]);
    first["depth_png"] = serde_json::json!(tmp.join("grey.png"));
    let grey_scene = format!("{first}\n");
    let mut failures = Vec::new();
    for case in CASES {
        let (dir, args) = match case.args.strip_prefix(ELSEWHERE) {
            Some(rest) => (tmp.clone(), rest),
            None => (root(), case.args),
        };
        let args: Vec<String> = args
            .split_whitespace()
            .map(|a| {
                a.replace("{tmp}", &tmp.display().to_string())
                    .replace("{root}", &root().display().to_string())
            })
            .collect();
        let stdin = match case.stdin {
            "@scene" => scene.clone(),
            "@grey-png" => grey_scene.clone(),
            other => other.to_owned(),
        };
        let out = run(&dir, &args, &stdin);
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let mut wrong = Vec::new();
        if out.status.code() != Some(case.code) {
            wrong.push(format!(
                "exit {:?}, expected {}",
                out.status.code(),
                case.code
            ));
        }
        let phrase = case
            .phrase
            .replace("{rho}", &line.to_string())
            .replace("{next}", &(line + 1).to_string());
        if !text.contains(&phrase) {
            wrong.push(format!("no {phrase:?}"));
        }
        if !case.absent.is_empty() && text.contains(case.absent) {
            wrong.push(format!("{:?} printed", case.absent));
        }
        if let Some(dump) = debug_dump(&text) {
            wrong.push(format!("a Debug dump ({dump:?})"));
        }
        if text.lines().any(|l| l.matches("(os error").count() > 1) {
            wrong.push("the OS error twice".into());
        }
        if !wrong.is_empty() {
            failures.push(format!("dapf {}: {}\n{text}", case.args, wrong.join("; ")));
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    assert!(
        failures.is_empty(),
        "{} of {} rows failed:\n{}",
        failures.len(),
        CASES.len(),
        failures.join("\n")
    );
    println!("{} rows", CASES.len());
}
