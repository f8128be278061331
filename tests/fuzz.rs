//! Fuzzing on the stable toolchain (no cargo-fuzz): every wire type's `validate`, the TOML
//! schema (mutations of `config/default.toml`), URDF loading and PNG replay input.
//!
//! Each target generates inputs from fixed, valid seeds by stacked mutations (bit flips,
//! byte insert/delete/duplicate, splices, interesting values such as 0, -1, NaN, inf,
//! `i64::MAX` and huge lengths; token- and line-level edits for TOML and URDF text,
//! chunk-level edits with valid CRCs for PNG) and purely random ones, feeds each to the
//! code under test inside `catch_unwind`, and checks that nothing panics and that every
//! rejection says what is wrong: a wire type's error names a real field of that type, a
//! configuration error its key and line (or the syntax position), a URDF or PNG error its
//! source.
//!
//! `DAPF_FUZZ_CASES` (default 3000) is the number of inputs per target, `DAPF_FUZZ_SEED`
//! (default 1, decimal or 0x-hex) the seed; `DAPF_FUZZ_CASE=i` runs only case `i`. Every
//! case is generated from (seed, target, index) alone, so a failure printed with its seed
//! and index is reproduced by those two. The first `DAPF_FUZZ_PRINT` (default 3) failing
//! inputs are printed (text, or hex); all are saved under the cargo target tmp dir. `scripts/fuzz.sh [CASES]` runs 10⁵ per target.
//! Each test prints one line `fuzz <target>: N inputs, A accepted, R rejected, P panics,
//! F failed checks, T s`.

use std::any::Any;
use std::cell::{Cell, RefCell};
use std::fmt::Debug;
use std::marker::PhantomData;
use std::mem::{offset_of, size_of};
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Once;
use std::time::Instant;

use dapf_camera::{
    read_depth_png, write_frame_png, CameraConfig, CameraStepError, FrameOut, ReplayOpenError,
    ReplaySource, SourceKind,
};
use dapf_ipc_types::{
    validate_color_frame, validate_depth_frame, ApfCommand, CameraIntrinsics, ControllerKind,
    FieldIndex, FrameEncoding, FrameHeader, Health, JointState, LiveConfig, Pose, ProcessState,
    SampleHeader, ValidationError, MAX_IMAGE_DIMENSION, MAX_JOINTS,
};
use dapf_kinematics::{forward_kinematics, BodyModel, DecoupledModel, Model, Workspace};

// ---------------------------------------------------------------------------------------
// Harness: settings, random numbers, the per-input loop.
// ---------------------------------------------------------------------------------------

/// Inputs per target when `DAPF_FUZZ_CASES` is not set: what `cargo test` runs in CI.
const DEFAULT_CASES: u64 = 3000;

/// Seed when `DAPF_FUZZ_SEED` is not set.
const DEFAULT_SEED: u64 = 1;

/// Failing inputs printed in full per target when `DAPF_FUZZ_PRINT` is not set (all are
/// counted and saved).
const PRINTED_FAILURES: u64 = 3;

struct Settings {
    cases: u64,
    seed: u64,
    only: Option<u64>,
    printed: u64,
}

fn parse_u64(name: &str, text: &str) -> u64 {
    let t = text.trim().replace('_', "");
    let parsed = match t.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => t.parse(),
    };
    parsed.unwrap_or_else(|e| panic!("{name} = {text:?}: {e}"))
}

impl Settings {
    fn from_env() -> Self {
        let var = |name: &str| std::env::var(name).ok().map(|v| parse_u64(name, &v));
        Self {
            cases: var("DAPF_FUZZ_CASES").unwrap_or(DEFAULT_CASES),
            seed: var("DAPF_FUZZ_SEED").unwrap_or(DEFAULT_SEED),
            only: var("DAPF_FUZZ_CASE"),
            printed: var("DAPF_FUZZ_PRINT").unwrap_or(PRINTED_FAILURES),
        }
    }
}

/// SplitMix64: small, fast, and the same on every platform and toolchain.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The generator of case `index` of `target`.
    fn for_case(seed: u64, target: &str, index: u64) -> Self {
        // FNV-1a of the target name, so that targets draw different streams.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in target.bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        let mut r = Rng::new(seed ^ h);
        let mixed = r.next_u64() ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        Rng::new(mixed)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n`; `n` must be > 0.
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// Uniform in `lo..=hi`.
    fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.below(hi - lo + 1)
    }

    /// True with probability `1 / n`.
    fn one_in(&mut self, n: usize) -> bool {
        self.below(n) == 0
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    fn byte(&mut self) -> u8 {
        self.next_u64() as u8
    }

    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.byte()).collect()
    }

    /// 1, 2, 3, … with probability halving each step, at most `max`.
    fn stack(&mut self, max: usize) -> usize {
        let mut k = 1;
        while k < max && self.one_in(2) {
            k += 1;
        }
        k
    }
}

/// What the code under test made of an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    Accepted,
    Rejected,
}

/// How to print an input.
#[derive(Debug, Clone, Copy)]
enum Show {
    Text,
    Hex,
}

thread_local! {
    /// Set while a case runs: its panic is recorded, not printed.
    static CAPTURING: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Installs (once) a panic hook that records the panics of fuzz cases instead of printing
/// them, and leaves every other panic to the default hook.
fn install_panic_hook() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let default = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if CAPTURING.with(Cell::get) {
                LAST_PANIC.with(|p| *p.borrow_mut() = Some(info.to_string()));
            } else {
                default(info);
            }
        }));
    });
}

fn panic_message(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(non-string panic payload)".to_owned()
    }
}

fn hex_dump(bytes: &[u8]) -> String {
    const MAX: usize = 8192;
    let mut out = String::new();
    for (row, chunk) in bytes[..bytes.len().min(MAX)].chunks(32).enumerate() {
        out.push_str(&format!("{:06x} ", row * 32));
        for b in chunk {
            out.push_str(&format!("{b:02x}"));
        }
        out.push('\n');
    }
    if bytes.len() > MAX {
        out.push_str(&format!("… {} more bytes\n", bytes.len() - MAX));
    }
    out
}

/// Where failing inputs are saved.
fn failure_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures")
}

/// Runs `target`: generates each case's input, checks it inside `catch_unwind`, prints the
/// summary line and fails the test on any panic or failed check.
fn fuzz(
    target: &str,
    show: Show,
    generate: impl Fn(&mut Rng) -> Vec<u8>,
    check: impl Fn(&[u8]) -> Result<Verdict, String>,
) {
    install_panic_hook();
    let settings = Settings::from_env();
    let cases = match settings.only {
        Some(i) => i..i + 1,
        None => 0..settings.cases,
    };
    let (mut accepted, mut rejected, mut panics, mut failed) = (0_u64, 0_u64, 0_u64, 0_u64);
    let mut first_failure = None;
    let start = Instant::now();
    for index in cases.clone() {
        let mut rng = Rng::for_case(settings.seed, target, index);
        let input = generate(&mut rng);
        LAST_PANIC.with(|p| p.borrow_mut().take());
        CAPTURING.with(|c| c.set(true));
        let result = panic::catch_unwind(AssertUnwindSafe(|| check(&input)));
        CAPTURING.with(|c| c.set(false));
        let problem = match result {
            Ok(Ok(Verdict::Accepted)) => {
                accepted += 1;
                continue;
            }
            Ok(Ok(Verdict::Rejected)) => {
                rejected += 1;
                continue;
            }
            Ok(Err(message)) => {
                failed += 1;
                format!("failed check: {message}")
            }
            Err(payload) => {
                panics += 1;
                let hook = LAST_PANIC.with(|p| p.borrow_mut().take());
                format!(
                    "PANIC: {}",
                    hook.unwrap_or_else(|| panic_message(payload.as_ref()))
                )
            }
        };
        let n = panics + failed;
        first_failure.get_or_insert(index);
        let _ = std::fs::create_dir_all(failure_dir());
        let saved = failure_dir().join(format!("{target}-seed{}-case{index}.bin", settings.seed));
        let _ = std::fs::write(&saved, &input);
        if n <= settings.printed {
            let body = match show {
                Show::Text => String::from_utf8_lossy(&input).into_owned(),
                Show::Hex => hex_dump(&input),
            };
            eprintln!(
                "fuzz {target}: case {index} (DAPF_FUZZ_SEED={seed}): {problem}\n\
                 reproduce: DAPF_FUZZ_SEED={seed} DAPF_FUZZ_CASE={index} cargo test --release \
                 --test fuzz {target} -- --nocapture\n\
                 input ({len} bytes, saved to {saved}):\n{body}\n---- end of input ----",
                seed = settings.seed,
                len = input.len(),
                saved = saved.display(),
            );
        }
    }
    let inputs = cases.end - cases.start;
    println!(
        "fuzz {target}: {inputs} inputs, {accepted} accepted, {rejected} rejected, {panics} panics, \
         {failed} failed checks, {:.2} s",
        start.elapsed().as_secs_f64()
    );
    assert!(
        panics == 0 && failed == 0,
        "fuzz {target}: {panics} panics and {failed} failed checks with DAPF_FUZZ_SEED={}; \
         the first is case {}, inputs saved in {}",
        settings.seed,
        first_failure.unwrap_or_default(),
        failure_dir().display()
    );
}

// ---------------------------------------------------------------------------------------
// Mutations.
// ---------------------------------------------------------------------------------------

const INTERESTING_U64: &[u64] = &[
    0,
    1,
    2,
    3,
    6,
    7,
    8,
    0x7f,
    0x80,
    0xff,
    0x100,
    0x7fff,
    0x8000,
    0xffff,
    0x1_0000,
    8191,
    8192,
    8193,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
    0x1_0000_0000,
    i64::MAX as u64,
    1 << 63,
    u64::MAX - 1,
    u64::MAX,
];

const INTERESTING_F64: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    -0.5,
    2.0,
    1.0 + 1e-7,
    1.0 + 1e-5,
    1e-7,
    f64::EPSILON,
    f64::MIN_POSITIVE,
    5e-324,
    f64::MAX,
    f64::MIN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NAN,
    8192.0,
    8192.5,
    640.0,
    480.0,
    1e300,
    -1e-300,
    0.001,
    1e6,
    std::f64::consts::PI,
];

/// Bit patterns of NaNs the constants above do not give: signalling, negative, payloads.
const NAN_BITS: &[u64] = &[
    0x7ff0_0000_0000_0001,
    0xfff8_0000_0000_0000,
    0x7fff_ffff_ffff_ffff,
    0xffff_ffff_ffff_ffff,
];

fn interesting_word(rng: &mut Rng) -> [u8; 8] {
    match rng.below(4) {
        0 => rng.pick(INTERESTING_U64).to_le_bytes(),
        1 => (*rng.pick(INTERESTING_U64) as i64)
            .wrapping_neg()
            .to_le_bytes(),
        2 if rng.one_in(4) => rng.pick(NAN_BITS).to_le_bytes(),
        _ => rng.pick(INTERESTING_F64).to_le_bytes(),
    }
}

/// Applies one random byte-level mutation to `data`; `corpus` supplies splices, `dict`
/// tokens to insert.
fn mutate_bytes(rng: &mut Rng, data: &mut Vec<u8>, corpus: &[&[u8]], dict: &[&[u8]]) {
    let len = data.len();
    let at = |rng: &mut Rng| if len == 0 { 0 } else { rng.below(len) };
    match rng.below(15) {
        // Flip one bit.
        0 if len > 0 => {
            let i = at(rng);
            data[i] ^= 1 << rng.below(8);
        }
        // Random or interesting byte.
        1 if len > 0 => {
            let i = at(rng);
            data[i] = rng.byte();
        }
        2 if len > 0 => {
            let i = at(rng);
            data[i] = *rng.pick(&[0, 1, 0x7f, 0x80, 0xff, 0xfe, b'0', b'\n', b'"', b'<']);
        }
        // An interesting 8-, 4- or 2-byte value, little or big endian, often aligned.
        3 | 4 if len > 0 => {
            let word = interesting_word(rng);
            let width = *rng.pick(&[8, 8, 4, 2]);
            let mut bytes = word[..width].to_vec();
            if width == 4 {
                bytes = (*rng.pick(INTERESTING_U64) as u32).to_le_bytes().to_vec();
            }
            if rng.one_in(4) {
                bytes.reverse();
            }
            let mut i = at(rng);
            if !rng.one_in(4) {
                i -= i % width;
            }
            for (k, b) in bytes.into_iter().enumerate() {
                if let Some(d) = data.get_mut(i + k) {
                    *d = b;
                }
            }
        }
        // Add or subtract a little from a byte or a 4/8-byte word.
        5 if len > 0 => {
            let delta = rng.range(1, 16) as u64;
            let width = *rng.pick(&[1, 4, 8]);
            let i = at(rng);
            if i + width <= len {
                let mut w = [0_u8; 8];
                w[..width].copy_from_slice(&data[i..i + width]);
                let v = u64::from_le_bytes(w);
                let v = if rng.one_in(2) {
                    v.wrapping_add(delta)
                } else {
                    v.wrapping_sub(delta)
                };
                data[i..i + width].copy_from_slice(&v.to_le_bytes()[..width]);
            }
        }
        // Insert random bytes.
        6 => {
            let i = at(rng);
            let n = rng.range(1, 16);
            let bytes = rng.bytes(n);
            data.splice(i..i, bytes);
        }
        // Delete a range.
        7 if len > 0 => {
            let i = at(rng);
            let n = rng.range(1, (len - i).clamp(1, 64));
            data.drain(i..i + n);
        }
        // Duplicate a range somewhere else.
        8 if len > 0 => {
            let i = at(rng);
            let n = rng.range(1, (len - i).clamp(1, 64));
            let chunk = data[i..i + n].to_vec();
            let j = rng.below(len + 1);
            data.splice(j..j, chunk);
        }
        // Overwrite with, or insert, a chunk of another seed.
        9 if !corpus.is_empty() => {
            let other = *rng.pick(corpus);
            if !other.is_empty() {
                let i = rng.below(other.len());
                let n = rng.range(1, (other.len() - i).clamp(1, 128));
                let chunk = &other[i..i + n];
                let j = at(rng);
                if rng.one_in(2) {
                    data.splice(j..j, chunk.iter().copied());
                } else {
                    let end = (j + n).min(len);
                    data.splice(j..end, chunk.iter().copied());
                }
            }
        }
        // Insert a dictionary token.
        10 if !dict.is_empty() => {
            let token = *rng.pick(dict);
            let i = rng.below(len + 1);
            data.splice(i..i, token.iter().copied());
        }
        // Swap two chunks of the same length.
        11 if len > 2 => {
            let n = rng.range(1, (len / 2).min(32));
            let i = rng.below(len - n + 1);
            let j = rng.below(len - n + 1);
            if i + n <= j || j + n <= i {
                for k in 0..n {
                    data.swap(i + k, j + k);
                }
            }
        }
        // Truncate.
        12 if len > 0 => data.truncate(at(rng)),
        // Fill a range with one byte.
        13 if len > 0 => {
            let i = at(rng);
            let n = rng.range(1, (len - i).clamp(1, 64));
            let random = rng.byte();
            let b = *rng.pick(&[0, 0xff, random]);
            data[i..i + n].fill(b);
        }
        // Randomise a range.
        _ if len > 0 => {
            let i = at(rng);
            let n = rng.range(1, (len - i).clamp(1, 16));
            for d in &mut data[i..i + n] {
                *d = rng.byte();
            }
        }
        _ => data.push(rng.byte()),
    }
}

/// The largest char boundary of `s` at or below `i`.
fn floor_boundary(s: &str, mut i: usize) -> usize {
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Spans of number-like tokens (`-1.5e3`, `0x7f`, `6.28318530718`) in `text`.
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            || (matches!(b[i], b'-' | b'+') && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let after_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !after_word {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || matches!(b[i], b'.' | b'_')) {
                i += 1;
            }
            spans.push((s, i));
        } else {
            i += 1;
        }
    }
    spans
}

/// Spans of the contents of `"…"` strings (escapes not honoured).
fn string_spans(text: &str) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    for (offset, line) in line_offsets(text) {
        let quotes: Vec<usize> = line.match_indices('"').map(|(i, _)| i).collect();
        for pair in quotes.chunks_exact(2) {
            spans.push((offset + pair[0] + 1, offset + pair[1]));
        }
    }
    spans
}

fn line_offsets(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split_inclusive('\n').scan(0, |offset, line| {
        let start = *offset;
        *offset += line.len();
        Some((start, line))
    })
}

/// The text language a text mutator works in: its dictionaries.
struct Grammar {
    /// Replacements for a number token.
    numbers: &'static [&'static str],
    /// Replacements for the contents of a string.
    strings: &'static [&'static str],
    /// Whole lines to insert.
    lines: &'static [&'static str],
}

const TOML_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "0.0",
    "-0.0",
    "0.5",
    "nan",
    "+nan",
    "-nan",
    "inf",
    "+inf",
    "-inf",
    "1e308",
    "1e309",
    "-1e309",
    "5e-324",
    "1e-320",
    "1e-7",
    "9223372036854775807",
    "-9223372036854775808",
    "9223372036854775808",
    "18446744073709551615",
    "4294967295",
    "4294967296",
    "2147483647",
    "2147483648",
    "65535",
    "65536",
    "99",
    "100",
    "200",
    "201",
    "8192",
    "8193",
    "0.001",
    "1000000",
    "0x7fffffff",
    "0b1",
    "0o7",
    "1_000",
    "3.0",
    "0.999999",
    "2.0000001",
    "true",
    "false",
    "\"\"",
    "\"x\"",
    "[]",
    "[0]",
    "{}",
    "1979-05-27",
    "07:32:00",
];

const TOML_STRINGS: &[&str] = &[
    "",
    "x",
    "dapf",
    "dls",
    "tcp",
    "whole-body",
    "replay",
    "sim",
    "hsv",
    "always",
    "never",
    "on-failure",
    "ur10e",
    "supsi",
    "robots/ur10e.urdf",
    "robots/supsi.urdf",
    "/nonexistent",
    ".",
    "..",
    "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa",
    "A-Z",
    "é",
    "\\u0000",
    "\\n",
    "\\",
    "tool0",
    "flange",
    "base",
    "oppose-velocity",
    "away",
    "driver",
    "camera",
    "apf",
    "robot",
    "task",
    "segmentation",
    "apf.rho_m",
    "segmentation.hsv",
    "driver.kp",
    "camera.rate_hz",
];

const TOML_LINES: &[&str] = &[
    "[camera.replay]",
    "dir = \"/nonexistent\"",
    "dir = \".\"",
    "source = \"replay\"",
    "urdf = \"robots/ur10e.urdf\"",
    "urdf = \"robots/supsi.urdf\"",
    "urdf = \"/nonexistent.urdf\"",
    "tip = \"tool0\"",
    "tip = \"nope\"",
    "model = \"supsi\"",
    "model = \"nope\"",
    "[[task.waypoints]]",
    "name = \"a\"",
    "position = [0.4, -0.7, 0.3]",
    "position = [9.0, 9.0, 9.0]",
    "rpy = [3.141592653589793, 0.0, 0.0]",
    "dwell_s = 0.5",
    "[robot.body]",
    "radii_m = { upper_arm = 0.08 }",
    "radii_m = { nope = 0.08 }",
    "tool = { length_m = 0.15, radius_m = 0.05 }",
    "tool = { length_m = -1.0, radius_m = 0.0 }",
    "[processes.x]",
    "binary = \"x\"",
    "depends_on = [\"x\"]",
    "depends_on = [\"driver\"]",
    "sections = [\"nope\"]",
    "sections = [\"apf\"]",
    "live = [\"apf.nope\"]",
    "live = [\"apf.rho_m\"]",
    "live = [\"apf\"]",
    "[nope]",
    "x = 1",
    "kp = [1.0, 2.0]",
    "kp = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
    "[apf.ssm]",
    "enabled = false",
    "controller = \"dls\"",
    "repulsion = \"tcp\"",
    "mode = \"nope\"",
    "= 1",
    "[",
    "]]",
    "[[",
    "a.b.c = 1",
    "\"quoted key\" = 1",
    "x = 1979-05-27T07:32:00Z",
    "x = { a = 1 }",
    "x = [1, \"a\"]",
    "priority = 100",
    "cpus = [0, 99999]",
    "backoff_initial_ms = 0",
    "stop_first = [\"nope\"]",
    "heartbeat_timeout_periods = 0",
    "iceoryx2_prefix = \"\"",
    "[supervisor]",
    "[driver.sim]",
    "[task]",
    "[apf]",
    "[camera]",
    "[robot]",
    "[scenario]",
    "[segmentation]",
    "[driver]",
    "rate_hz = 1000.0",
    "rate_hz = 1e-300",
    "speed_scale = 0.0",
    "per_link = [0, 0, 0, 0, 0, 0]",
    "per_link = [40, 40, 40, 40, 40, 40]",
    "tcp = false",
    "'''",
    "\"\"\"",
    "x = '''\nmulti\n'''",
    "# comment",
    "",
];

const TOML_GRAMMAR: Grammar = Grammar {
    numbers: TOML_NUMBERS,
    strings: TOML_STRINGS,
    lines: TOML_LINES,
};

const XML_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "1e309",
    "-1e309",
    "5e-324",
    "1e-300",
    "",
    "abc",
    "1 2",
    "0 0 0 0",
    "0 0",
    "0 0 0",
    "1 1 1",
    "1e-13 0 0",
    "3.141592653589793",
    "6.28318530718",
    "100",
    "9223372036854775807",
    "0x10",
    " ",
];

const XML_STRINGS: &[&str] = &[
    "",
    "revolute",
    "continuous",
    "fixed",
    "prismatic",
    "floating",
    "planar",
    "nope",
    "base",
    "tool0",
    "flange",
    "shoulder_link",
    "wrist_3_link",
    "x.stl",
    "package://x.dae",
    "0 0 1",
    "0 0 0",
    "nan nan nan",
    "&amp;",
    "é",
];

const XML_LINES: &[&str] = &[
    "<joint name=\"x\" type=\"revolute\"><parent link=\"base\"/><child link=\"x\"/><axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/></joint>",
    "<joint name=\"y\" type=\"revolute\"><parent link=\"tool0\"/><child link=\"y\"/><limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/></joint>",
    "<joint name=\"z\" type=\"fixed\"><parent link=\"tool0\"/><child link=\"base\"/></joint>",
    "<link name=\"x\"/>",
    "<link name=\"y\"><collision><geometry><mesh filename=\"x.stl\"/></geometry></collision></link>",
    "<collision><geometry><mesh filename=\"x.stl\"/></geometry></collision>",
    "<collision><origin xyz=\"0 0 0\"/><geometry><box size=\"0 0 0\"/></geometry></collision>",
    "<collision><geometry><sphere radius=\"nan\"/></geometry></collision>",
    "<collision><geometry><cylinder radius=\"-1\" length=\"1e309\"/></geometry></collision>",
    "<collision><geometry><capsule radius=\"0.1\" length=\"0.2\"/></geometry></collision>",
    "<collision name=\"\"><geometry><box size=\"1 2 3\"/></geometry></collision>",
    "<origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>",
    "<axis xyz=\"0 0 0\"/>",
    "<limit lower=\"1\" upper=\"-1\" velocity=\"0\" effort=\"1\"/>",
    "<mimic joint=\"x\"/>",
    "<!-- comment -->",
    "<![CDATA[x]]>",
    "&unknown;",
    "<?xml version=\"1.0\"?>",
    "<robot name=\"y\">",
    "</robot>",
    "</link>",
    "</joint>",
    "<",
    ">",
    "\"",
];

const XML_GRAMMAR: Grammar = Grammar {
    numbers: XML_NUMBERS,
    strings: XML_STRINGS,
    lines: XML_LINES,
};

fn replace_span(text: &mut String, (s, e): (usize, usize), with: &str) {
    text.replace_range(s..e, with);
}

/// Applies one random text mutation: token, line or byte level.
fn mutate_text(rng: &mut Rng, text: &mut String, grammar: &Grammar, corpus: &[&str]) {
    match rng.below(16) {
        // A number replaced by an interesting one.
        0..=2 => {
            let spans = number_spans(text);
            if !spans.is_empty() {
                let span = *rng.pick(&spans);
                let with = *rng.pick(grammar.numbers);
                replace_span(text, span, with);
            }
        }
        // A number replaced by another number of the text (units, ranges, indices).
        3 => {
            let spans = number_spans(text);
            if spans.len() > 1 {
                let from = *rng.pick(&spans);
                let token = text[from.0..from.1].to_owned();
                let span = *rng.pick(&spans);
                replace_span(text, span, &token);
            }
        }
        // A string's contents replaced.
        4 | 5 => {
            let spans = string_spans(text);
            if !spans.is_empty() {
                let span = *rng.pick(&spans);
                let with = if rng.one_in(3) {
                    let other = *rng.pick(&spans);
                    text[other.0..other.1].to_owned()
                } else {
                    (*rng.pick(grammar.strings)).to_owned()
                };
                replace_span(text, span, &with);
            }
        }
        // Line edits: delete, duplicate, swap, move, insert from the dictionary, (un)comment.
        6..=11 => {
            let mut lines: Vec<String> = text.split('\n').map(str::to_owned).collect();
            let n = lines.len();
            let i = rng.below(n);
            match rng.below(8) {
                0 | 1 => {
                    let k = rng.stack(4).min(n - i);
                    lines.drain(i..i + k);
                }
                2 => {
                    let line = lines[i].clone();
                    lines.insert(rng.below(n + 1), line);
                }
                3 => {
                    let j = rng.below(n);
                    lines.swap(i, j);
                }
                4 => {
                    let line = lines.remove(i);
                    lines.insert(rng.below(n), line);
                }
                5 => {
                    // Swap the keys (or first words) of two `key = value` lines.
                    let j = rng.below(n);
                    if let (Some((ka, va)), Some((kb, vb))) =
                        (lines[i].split_once('='), lines[j].split_once('='))
                    {
                        let (a, b) = (format!("{kb}={va}"), format!("{ka}={vb}"));
                        lines[i] = a;
                        lines[j] = b;
                    }
                }
                6 => {
                    let line = *rng.pick(grammar.lines);
                    lines.insert(rng.below(n + 1), line.to_owned());
                }
                _ => {
                    let line = &mut lines[i];
                    if let Some(rest) = line.trim_start().strip_prefix('#') {
                        *line = rest.trim_start().to_owned();
                    } else if let Some(rest) = line.trim_start().strip_prefix("<!--") {
                        *line = rest.to_owned();
                    } else {
                        line.insert(0, '#');
                    }
                }
            }
            *text = lines.join("\n");
        }
        // A line of another seed spliced in.
        12 if !corpus.is_empty() => {
            let other = *rng.pick(corpus);
            let lines: Vec<&str> = other.split('\n').collect();
            let k = rng.stack(8);
            let i = rng.below(lines.len());
            let chunk = lines[i..(i + k).min(lines.len())].join("\n");
            let at = floor_boundary(text, rng.below(text.len() + 1));
            let at = text[..at].rfind('\n').map_or(0, |p| p + 1);
            text.insert_str(at, &format!("{chunk}\n"));
        }
        // Truncate.
        13 => {
            let at = floor_boundary(text, rng.below(text.len() + 1));
            text.truncate(at);
        }
        // Byte level, then back to text.
        _ => {
            let mut bytes = std::mem::take(text).into_bytes();
            let corpus: Vec<&[u8]> = corpus.iter().map(|s| s.as_bytes()).collect();
            let dict: Vec<&[u8]> = grammar
                .numbers
                .iter()
                .chain(grammar.lines)
                .map(|s| s.as_bytes())
                .collect();
            for _ in 0..rng.stack(4) {
                mutate_bytes(rng, &mut bytes, &corpus, &dict);
            }
            *text = String::from_utf8_lossy(&bytes).into_owned();
        }
    }
}

/// A text input: a seed with stacked text mutations, or (rarely) random printable bytes.
fn generate_text(rng: &mut Rng, seeds: &[&str], grammar: &Grammar) -> Vec<u8> {
    if rng.one_in(50) {
        let n = rng.below(512);
        let alphabet = b" \n=[]{}<>/\"'#.,-_0123456789abcdefxyz";
        return (0..n).map(|_| *rng.pick(alphabet)).collect();
    }
    let mut text = (*rng.pick(seeds)).to_owned();
    for _ in 0..rng.stack(8) {
        mutate_text(rng, &mut text, grammar, seeds);
    }
    text.into_bytes()
}

// ---------------------------------------------------------------------------------------
// Wire types: plain data read from arbitrary bytes.
// ---------------------------------------------------------------------------------------

/// The array dimensions of a field type; implemented only for plain integers and floats,
/// arrays of them, and the wire types' nested plain structs, so a layout that names a
/// `bool`, `char` or enum field does not compile.
trait Dims {
    const DIMS: &'static [usize];
}

macro_rules! scalar_dims {
    ($($t:ty),*) => { $(impl Dims for $t { const DIMS: &'static [usize] = &[]; })* };
}
scalar_dims!(u8, u32, u64, f64, SampleHeader, CameraIntrinsics, Pose);

impl<const N: usize> Dims for [u8; N] {
    const DIMS: &'static [usize] = &[N];
}
impl<const N: usize> Dims for [f64; N] {
    const DIMS: &'static [usize] = &[N];
}
impl<const N: usize, const M: usize> Dims for [[f64; M]; N] {
    const DIMS: &'static [usize] = &[N, M];
}

#[derive(Debug)]
struct FieldInfo {
    path: &'static str,
    offset: usize,
    size: usize,
    dims: &'static [usize],
}

/// A wire type's fields, as listed here; [`Plain::new`] checks that they cover every byte.
#[derive(Debug)]
struct Layout {
    name: &'static str,
    size: usize,
    fields: Vec<FieldInfo>,
    nested: Vec<Layout>,
}

/// `layout!(Type { field: FieldType, … } nested [layouts])`: the field types are checked
/// against the struct's by the compiler.
macro_rules! layout {
    ($ty:ident { $($field:ident : $fty:ty),* $(,)? } nested [$($nested:expr),*]) => {{
        $(let _: fn(&$ty) -> &$fty = |v| &v.$field;)*
        Plain::<$ty>::new(Layout {
            name: stringify!($ty),
            size: size_of::<$ty>(),
            fields: vec![$(FieldInfo {
                path: concat!(stringify!($ty), ".", stringify!($field)),
                offset: offset_of!($ty, $field),
                size: size_of::<$fty>(),
                dims: <$fty as Dims>::DIMS,
            }),*],
            nested: vec![$($nested.layout),*],
        })
    }};
}

/// A `Copy` type proven to be plain data: its listed fields are all plain (see [`Dims`]),
/// nested types are plain, and the fields cover every byte (no padding). So any byte
/// pattern of its size is a valid value, and every byte of a value is initialised.
struct Plain<T> {
    layout: Layout,
    _type: PhantomData<T>,
}

impl<T: Copy> Plain<T> {
    fn new(layout: Layout) -> Self {
        assert_eq!(layout.size, size_of::<T>());
        let mut fields: Vec<&FieldInfo> = layout.fields.iter().collect();
        fields.sort_by_key(|f| f.offset);
        let mut end = 0;
        for f in fields {
            assert_eq!(
                f.offset, end,
                "{}: bytes {end}..{} are padding or an unlisted field: update its layout in \
                 tests/fuzz.rs",
                layout.name, f.offset
            );
            end = f.offset + f.size;
        }
        assert_eq!(
            end, layout.size,
            "{}: the listed fields end at byte {end} of {}: update its layout in tests/fuzz.rs",
            layout.name, layout.size
        );
        Self {
            layout,
            _type: PhantomData,
        }
    }

    fn read(&self, bytes: &[u8]) -> T {
        assert_eq!(bytes.len(), size_of::<T>());
        // SAFETY: `Plain::new` checked that `T` is plain data without padding, so every
        // bit pattern of `size_of::<T>()` bytes is a valid `T`; the read is unaligned.
        unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
    }

    fn to_bytes(&self, value: &T) -> Vec<u8> {
        // SAFETY: `T` has no padding (`Plain::new`), so all its bytes are initialised.
        unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
            .to_vec()
    }
}

fn sample_header_layout() -> Plain<SampleHeader> {
    layout!(SampleHeader { seq: u64, stamp_ns: u64, source_seq: u64, source_stamp_ns: u64 } nested [])
}

fn pose_layout() -> Plain<Pose> {
    layout!(Pose { position: [f64; 3], rotation: [[f64; 3]; 3] } nested [])
}

fn intrinsics_layout() -> Plain<CameraIntrinsics> {
    layout!(CameraIntrinsics { fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32 } nested [])
}

fn joint_state_layout() -> Plain<JointState> {
    layout!(JointState {
        header: SampleHeader,
        n_joints: u32,
        reserved: u32,
        position: [f64; MAX_JOINTS],
        velocity: [f64; MAX_JOINTS],
        acceleration: [f64; MAX_JOINTS],
    } nested [sample_header_layout()])
}

fn apf_command_layout() -> Plain<ApfCommand> {
    layout!(ApfCommand {
        header: SampleHeader,
        n_joints: u32,
        controller: u32,
        scene_unknown: u8,
        reserved: [u8; 7],
        q_dot_rep: [f64; MAX_JOINTS],
        q_dot_min: [f64; MAX_JOINTS],
        q_dot_max: [f64; MAX_JOINTS],
        f_act: f64,
    } nested [sample_header_layout()])
}

fn frame_header_layout() -> Plain<FrameHeader> {
    layout!(FrameHeader {
        header: SampleHeader,
        intrinsics: CameraIntrinsics,
        camera_pose: Pose,
        depth_scale_m: f64,
        encoding: u32,
        reserved: u32,
    } nested [sample_header_layout(), intrinsics_layout(), pose_layout()])
}

fn health_layout() -> Plain<Health> {
    layout!(Health {
        header: SampleHeader,
        pid: u32,
        state: u32,
        cycles: u64,
        rate_hz: f64,
        cycle_p50_us: f64,
        cycle_p99_us: f64,
        cycle_max_us: f64,
        deadline_misses: u64,
        frames: u64,
        frame_rate_hz: f64,
        frame_misses: u64,
        rejected_samples: u64,
        config_generation: u64,
        probe: f64,
        warnings: u32,
        reserved: u32,
        name: [u8; dapf_ipc_types::HEALTH_NAME_LEN],
        last_error: [u8; dapf_ipc_types::HEALTH_ERROR_LEN],
    } nested [sample_header_layout()])
}

fn live_config_layout() -> Plain<LiveConfig> {
    layout!(LiveConfig {
        header: SampleHeader,
        generation: u64,
        toml_len: u32,
        reserved: u32,
        toml: [u8; dapf_ipc_types::LIVE_CONFIG_TOML_LEN],
    } nested [sample_header_layout()])
}

impl Layout {
    fn find(&self, path: &str) -> Option<&FieldInfo> {
        self.fields
            .iter()
            .find(|f| f.path == path)
            .or_else(|| self.nested.iter().find_map(|n| n.find(path)))
    }
}

/// Checks that a rejection names a real field of the layout's type (or of a type nested in
/// it), with an index inside the field's array, and that its message starts with that
/// field. `PayloadLength`, the one frame-level error, is accepted when `payload_ok`.
fn check_rejection(layout: &Layout, err: &ValidationError, payload_ok: bool) -> Result<(), String> {
    let message = err.to_string();
    let Some(field) = err.field() else {
        return match err {
            ValidationError::PayloadLength { .. }
                if payload_ok && message.contains("frame payload") =>
            {
                Ok(())
            }
            _ => Err(format!(
                "{} rejection names no field: {message} ({err:?})",
                layout.name
            )),
        };
    };
    let Some(info) = layout.find(field.path) else {
        return Err(format!(
            "{} rejection names {:?}, not a field of {} or of a type in it: {message}",
            layout.name, field.path, layout.name
        ));
    };
    let index_ok = match field.index {
        FieldIndex::Whole => true,
        FieldIndex::Element(i) => info.dims.first().is_some_and(|&n| i < n),
        FieldIndex::Matrix(r, c) => matches!(info.dims, [n, m] if r < *n && c < *m),
    };
    if !index_ok {
        return Err(format!(
            "{} rejection names {field}, outside {} of dimensions {:?}: {message}",
            layout.name, info.path, info.dims
        ));
    }
    if !message.starts_with(&field.to_string()) {
        return Err(format!(
            "{} rejection names {field} but its message does not start with it: {message}",
            layout.name
        ));
    }
    Ok(())
}

/// A struct input: a valid seed with stacked mutations (mostly), or random bytes, or
/// interesting words.
fn generate_struct(rng: &mut Rng, size: usize, seeds: &[Vec<u8>]) -> Vec<u8> {
    let corpus: Vec<&[u8]> = seeds.iter().map(Vec::as_slice).collect();
    let mut data = match rng.below(20) {
        0 => rng.bytes(size),
        1 => (0..size.div_ceil(8))
            .flat_map(|_| match rng.below(3) {
                0 => [0; 8],
                1 => rng.next_u64().to_le_bytes(),
                _ => interesting_word(rng),
            })
            .collect(),
        2 => {
            // A seed with a few random words.
            let mut d = rng.pick(seeds).clone();
            for _ in 0..rng.stack(4) {
                let i = rng.below(size.div_ceil(8)) * 8;
                for (k, b) in rng.next_u64().to_le_bytes().into_iter().enumerate() {
                    if let Some(x) = d.get_mut(i + k) {
                        *x = b;
                    }
                }
            }
            d
        }
        _ => {
            let mut d = rng.pick(seeds).clone();
            for _ in 0..rng.stack(6) {
                mutate_bytes(rng, &mut d, &corpus, &[]);
            }
            d
        }
    };
    data.resize(size, 0);
    data
}

/// Fuzzes `validate` (and whatever else `check` calls) of a plain wire type.
fn fuzz_wire<T: Copy + Debug>(
    target: &str,
    plain: &Plain<T>,
    seeds: &[T],
    check: impl Fn(&T) -> Result<Verdict, String>,
) {
    let bytes: Vec<Vec<u8>> = seeds.iter().map(|s| plain.to_bytes(s)).collect();
    fuzz(
        target,
        Show::Hex,
        |rng| generate_struct(rng, size_of::<T>(), &bytes),
        |input| {
            let value = plain.read(input);
            let _ = format!("{value:?}");
            check(&value).map_err(|e| format!("{e}\nvalue: {value:?}"))
        },
    );
}

/// `validate`'s result, checked: deterministic, and a rejection names a field of `layout`.
fn validated(
    layout: &Layout,
    result: impl Fn() -> Result<(), ValidationError>,
) -> Result<Verdict, String> {
    let first = result();
    // Compared as text: a NaN in an error is not equal to itself.
    if format!("{first:?}") != format!("{:?}", result()) {
        return Err("validate is not deterministic".into());
    }
    match first {
        Ok(()) => Ok(Verdict::Accepted),
        Err(e) => check_rejection(layout, &e, false).map(|()| Verdict::Rejected),
    }
}

fn ensure(condition: bool, what: impl FnOnce() -> String) -> Result<(), String> {
    if condition {
        Ok(())
    } else {
        Err(format!("accepted, but {}", what()))
    }
}

fn check_used_and_unused(path: &str, values: &[f64], n: usize) -> Result<(), String> {
    for (i, v) in values.iter().enumerate() {
        if i < n {
            ensure(v.is_finite(), || format!("{path}[{i}] = {v} is not finite"))?;
        } else {
            ensure(*v == 0.0, || format!("unused {path}[{i}] = {v}"))?;
        }
    }
    Ok(())
}

fn headers() -> Vec<SampleHeader> {
    vec![
        SampleHeader::origin(1, 1_000),
        SampleHeader::derived_from(7, 2_000_000, &SampleHeader::origin(3, 1_999_000)),
        SampleHeader::default(),
        SampleHeader::origin(u64::MAX, u64::MAX),
    ]
}

#[test]
fn wire_sample_header() {
    let plain = sample_header_layout();
    fuzz_wire("wire_sample_header", &plain, &headers(), |h| {
        let verdict = validated(&plain.layout, || h.validate())?;
        if verdict == Verdict::Accepted {
            ensure(h.source_stamp_ns <= h.stamp_ns, || {
                "the source is stamped after the sample".into()
            })?;
            ensure(h.latency_ns() == h.stamp_ns - h.source_stamp_ns, || {
                "latency_ns is wrong".into()
            })?;
        }
        Ok(verdict)
    });
}

fn rotation_z(angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn poses() -> Vec<Pose> {
    vec![
        Pose::IDENTITY,
        Pose {
            position: [1.0, 0.0, 1.2],
            rotation: [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
        },
        Pose {
            position: [-0.5, -3.0, 0.8],
            rotation: rotation_z(0.7),
        },
    ]
}

#[test]
fn wire_pose() {
    let plain = pose_layout();
    fuzz_wire("wire_pose", &plain, &poses(), |p| {
        let verdict = validated(&plain.layout, || p.validate())?;
        if verdict == Verdict::Accepted {
            let all = p.position.iter().chain(p.rotation.iter().flatten());
            ensure(all.clone().all(|v| v.is_finite()), || {
                "a non-finite element".into()
            })?;
        }
        Ok(verdict)
    });
}

fn intrinsics() -> Vec<CameraIntrinsics> {
    vec![
        CameraIntrinsics {
            fx: 615.0,
            fy: 615.0,
            cx: 319.5,
            cy: 239.5,
            width: 640,
            height: 480,
        },
        CameraIntrinsics {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 1.0,
            width: 1,
            height: 1,
        },
        CameraIntrinsics {
            fx: 5000.0,
            fy: 5000.0,
            cx: 8192.0,
            cy: 0.0,
            width: MAX_IMAGE_DIMENSION,
            height: MAX_IMAGE_DIMENSION,
        },
    ]
}

fn check_intrinsics(i: &CameraIntrinsics) -> Result<(), String> {
    let max = MAX_IMAGE_DIMENSION;
    ensure((1..=max).contains(&i.width), || {
        format!("width {}", i.width)
    })?;
    ensure((1..=max).contains(&i.height), || {
        format!("height {}", i.height)
    })?;
    ensure(i.fx.is_finite() && i.fx > 0.0, || format!("fx {}", i.fx))?;
    ensure(i.fy.is_finite() && i.fy > 0.0, || format!("fy {}", i.fy))?;
    ensure((0.0..=f64::from(i.width)).contains(&i.cx), || {
        format!("cx {}", i.cx)
    })?;
    ensure((0.0..=f64::from(i.height)).contains(&i.cy), || {
        format!("cy {}", i.cy)
    })?;
    ensure(
        i.pixel_count() == i.width as usize * i.height as usize,
        || "pixel_count is wrong".into(),
    )
}

#[test]
fn wire_camera_intrinsics() {
    let plain = intrinsics_layout();
    fuzz_wire("wire_camera_intrinsics", &plain, &intrinsics(), |i| {
        let verdict = validated(&plain.layout, || i.validate())?;
        if verdict == Verdict::Accepted {
            check_intrinsics(i)?;
        }
        Ok(verdict)
    });
}

fn joint_states() -> Vec<JointState> {
    let values = [0.0, -1.57, 1.2, -0.3, 1.57, 0.0, 2.5];
    let mut seeds = Vec::new();
    for (n, header) in (1..=MAX_JOINTS).zip(headers().into_iter().cycle()) {
        let v: Vec<f64> = values[..n].iter().map(|x| x * 0.1).collect();
        let a: Vec<f64> = values[..n].iter().map(|x| -x).collect();
        seeds.push(JointState::from_slices(header, &values[..n], &v, &a).expect("valid"));
    }
    seeds
}

#[test]
fn wire_joint_state() {
    let plain = joint_state_layout();
    fuzz_wire("wire_joint_state", &plain, &joint_states(), |s| {
        let verdict = validated(&plain.layout, || s.validate())?;
        if verdict == Verdict::Accepted {
            let n = s.n_joints as usize;
            ensure((1..=MAX_JOINTS).contains(&n), || format!("n_joints {n}"))?;
            ensure(s.reserved == 0, || "reserved is not 0".into())?;
            ensure(s.header.validate().is_ok(), || {
                "its header is not valid".into()
            })?;
            check_used_and_unused("position", &s.position, n)?;
            check_used_and_unused("velocity", &s.velocity, n)?;
            check_used_and_unused("acceleration", &s.acceleration, n)?;
            let rebuilt = JointState::from_slices(
                s.header,
                &s.position[..n],
                &s.velocity[..n],
                &s.acceleration[..n],
            );
            ensure(rebuilt == Ok(*s), || {
                format!("from_slices of its used slots gives {rebuilt:?}")
            })?;
        }
        Ok(verdict)
    });
}

fn apf_commands() -> Vec<ApfCommand> {
    let mut seeds = Vec::new();
    for (k, header) in headers().into_iter().enumerate() {
        for n in [1, 6, 7] {
            let rep = [0.01, -0.2, 0.0, 0.0, 0.3, 0.0, 0.1];
            let min = [-1.0, -0.5, -1.0, 0.0, -2.0, -2.0, -3.0];
            let max = [1.0, 0.5, 0.0, 2.0, 2.0, 2.0, 3.0];
            let controller = if k % 2 == 0 {
                ControllerKind::DApf
            } else {
                ControllerKind::DlsApf
            };
            let f_act = [0.0, 0.25, 1.0][n % 3];
            let c = ApfCommand::from_slices(
                header,
                controller,
                &rep[..n],
                &min[..n],
                &max[..n],
                f_act,
                k >= 2,
            );
            seeds.push(c.expect("valid"));
        }
    }
    seeds
}

#[test]
fn wire_apf_command() {
    let plain = apf_command_layout();
    fuzz_wire("wire_apf_command", &plain, &apf_commands(), |c| {
        let verdict = validated(&plain.layout, || c.validate())?;
        if let Err(e) = c.controller() {
            check_rejection(&plain.layout, &e, false)?;
        }
        let _ = c.is_scene_unknown();
        if verdict == Verdict::Accepted {
            let n = c.n_joints as usize;
            ensure((1..=MAX_JOINTS).contains(&n), || format!("n_joints {n}"))?;
            let controller = c.controller().map_err(|e| format!("accepted, but {e}"))?;
            ensure(c.scene_unknown <= 1, || "scene_unknown > 1".into())?;
            ensure(c.reserved == [0; 7], || "reserved is not 0".into())?;
            check_used_and_unused("q_dot_rep", &c.q_dot_rep, n)?;
            check_used_and_unused("q_dot_min", &c.q_dot_min, n)?;
            check_used_and_unused("q_dot_max", &c.q_dot_max, n)?;
            for i in 0..n {
                ensure(c.q_dot_min[i] <= 0.0 && 0.0 <= c.q_dot_max[i], || {
                    format!(
                        "limits [{}, {}] of joint {i}",
                        c.q_dot_min[i], c.q_dot_max[i]
                    )
                })?;
            }
            ensure((0.0..=1.0).contains(&c.f_act), || {
                format!("f_act {}", c.f_act)
            })?;
            let rebuilt = ApfCommand::from_slices(
                c.header,
                controller,
                &c.q_dot_rep[..n],
                &c.q_dot_min[..n],
                &c.q_dot_max[..n],
                c.f_act,
                c.scene_unknown == 1,
            );
            ensure(rebuilt == Ok(*c), || {
                format!("from_slices of its used slots gives {rebuilt:?}")
            })?;
        }
        Ok(verdict)
    });
}

fn frame_headers() -> Vec<FrameHeader> {
    let mut seeds = Vec::new();
    for (k, ((header, intrinsics), pose)) in headers()
        .into_iter()
        .zip(intrinsics().into_iter().cycle())
        .zip(poses().into_iter().cycle())
        .enumerate()
    {
        for encoding in [FrameEncoding::Depth16, FrameEncoding::Bgr8] {
            let h = FrameHeader {
                header,
                intrinsics,
                camera_pose: pose,
                depth_scale_m: [0.001, 1e-4, 1.0, 0.000_125][k],
                encoding: encoding.into(),
                reserved: 0,
            };
            assert_eq!(h.validate(), Ok(()), "{h:?}");
            seeds.push(h);
        }
    }
    seeds
}

/// Checks both frame validators on a header and payload length, and the accessors.
fn check_frame(plain: &Plain<FrameHeader>, h: &FrameHeader, len: usize) -> Result<Verdict, String> {
    let layout = &plain.layout;
    let header = h.validate();
    if let Err(e) = header {
        check_rejection(layout, &e, false)?;
    }
    let pixels = u128::from(h.intrinsics.width) * u128::from(h.intrinsics.height);
    match h.expected_payload_len() {
        Ok(n) => {
            let channels = h.encoding().map_err(|e| format!("{e}"))?.channels();
            let exact = pixels * channels as u128;
            if n as u128 != exact {
                return Err(format!(
                    "expected_payload_len() = {n}, but width × height × channels = {exact}"
                ));
            }
        }
        Err(e) => {
            check_rejection(layout, &e, false)?;
            let max = MAX_IMAGE_DIMENSION;
            let sized =
                (1..=max).contains(&h.intrinsics.width) && (1..=max).contains(&h.intrinsics.height);
            if h.encoding().is_ok() && sized {
                return Err(format!(
                    "expected_payload_len fails with a valid encoding and size: {e}"
                ));
            }
        }
    }
    let mut verdict = Verdict::Rejected;
    for (encoding, result) in [
        (FrameEncoding::Depth16, validate_depth_frame(h, len)),
        (FrameEncoding::Bgr8, validate_color_frame(h, len)),
    ] {
        let expected_len = pixels * encoding.channels() as u128;
        match result {
            Ok(()) => {
                verdict = Verdict::Accepted;
                ensure(header.is_ok(), || "a frame of an invalid header".into())?;
                ensure(h.encoding() == Ok(encoding), || {
                    format!("a {encoding} frame of encoding {}", h.encoding)
                })?;
                ensure(len as u128 == expected_len, || {
                    format!("payload {len}, expected {expected_len}")
                })?;
                check_intrinsics(&h.intrinsics)?;
                ensure(h.depth_scale_m.is_finite() && h.depth_scale_m > 0.0, || {
                    format!("depth_scale_m {}", h.depth_scale_m)
                })?;
                ensure(h.reserved == 0, || "reserved is not 0".into())?;
            }
            Err(e) => {
                check_rejection(layout, &e, true)?;
                if let Err(he) = header {
                    if format!("{e:?}") != format!("{he:?}") {
                        return Err(format!(
                            "the {encoding} frame check says {e}, the header check {he}"
                        ));
                    }
                }
                if let ValidationError::PayloadLength { expected, got, .. } = e {
                    if got != len || expected as u128 != expected_len || expected == len {
                        return Err(format!("wrong payload error for {len} elements: {e}"));
                    }
                }
            }
        }
    }
    Ok(verdict)
}

#[test]
fn wire_frame_header() {
    let plain = frame_header_layout();
    let seeds: Vec<Vec<u8>> = frame_headers().iter().map(|h| plain.to_bytes(h)).collect();
    let size = size_of::<FrameHeader>();
    fuzz(
        "wire_frame_header",
        Show::Hex,
        |rng| {
            let mut input = generate_struct(rng, size, &seeds);
            let h = plain.read(&input);
            let pixels = (h.intrinsics.width as usize).wrapping_mul(h.intrinsics.height as usize);
            let exact = pixels.wrapping_mul(*rng.pick(&[1, 1, 3, 3, 2]));
            let len = match rng.below(8) {
                0 => exact.wrapping_add(1),
                1 => exact.wrapping_sub(1),
                2 => *rng.pick(INTERESTING_U64) as usize,
                3 => rng.next_u64() as usize,
                _ => exact,
            };
            input.extend_from_slice(&(len as u64).to_le_bytes());
            input
        },
        |input| {
            let (bytes, len) = input.split_at(size);
            let h = plain.read(bytes);
            let len = u64::from_le_bytes(len.try_into().expect("8 bytes")) as usize;
            let _ = format!("{h:?}");
            check_frame(&plain, &h, len).map_err(|e| format!("{e}\nheader: {h:?}\npayload: {len}"))
        },
    );
}

fn healths() -> Vec<Health> {
    let mut seeds = Vec::new();
    for (k, header) in headers().into_iter().enumerate() {
        let long = "x".repeat(32);
        let name = ["apf", "camera", long.as_str(), "é"][k];
        let state = [
            ProcessState::Starting,
            ProcessState::Healthy,
            ProcessState::Unhealthy,
            ProcessState::Stopped,
        ][k];
        let mut h = Health::new(header, [1, 4242, i32::MAX as u32, 77][k], name, state)
            .expect("valid heartbeat");
        h.cycles = 100_000;
        h.rate_hz = 499.9;
        h.cycle_p50_us = 21.0;
        h.cycle_p99_us = 48.5;
        h.cycle_max_us = 180.0;
        h.warnings = dapf_ipc_types::warnings::ALL >> k;
        h.probe = -1.5 * k as f64;
        if k % 2 == 1 {
            h.frames = 900;
            h.frame_rate_hz = 30.0;
            h.frame_misses = 3;
        }
        h.set_last_error(
            [
                "",
                "scene/obstacles older than 100 ms",
                &"é".repeat(80),
                "x",
            ][k],
        );
        assert_eq!(h.validate(), Ok(()));
        seeds.push(h);
    }
    seeds
}

#[test]
fn wire_health() {
    let plain = health_layout();
    fuzz_wire("wire_health", &plain, &healths(), |h| {
        let verdict = validated(&plain.layout, || h.validate())?;
        for e in [h.state().err(), h.name().err(), h.last_error().err()]
            .into_iter()
            .flatten()
        {
            check_rejection(&plain.layout, &e, false)?;
        }
        if verdict == Verdict::Accepted {
            h.state().map_err(|e| format!("accepted, but {e}"))?;
            let name = h.name().map_err(|e| format!("accepted, but {e}"))?;
            ensure(!name.is_empty(), || "the name is empty".into())?;
            h.last_error().map_err(|e| format!("accepted, but {e}"))?;
            ensure((1..=dapf_ipc_types::MAX_PID).contains(&h.pid), || {
                format!("pid {}", h.pid)
            })?;
            for (what, v) in [
                ("rate_hz", h.rate_hz),
                ("cycle_p50_us", h.cycle_p50_us),
                ("cycle_p99_us", h.cycle_p99_us),
                ("cycle_max_us", h.cycle_max_us),
                ("frame_rate_hz", h.frame_rate_hz),
            ] {
                ensure(v.is_finite() && v >= 0.0, || format!("{what} = {v}"))?;
            }
            ensure(h.probe.is_finite(), || format!("probe = {}", h.probe))?;
            ensure(
                h.frames > 0 || (h.frame_rate_hz == 0.0 && h.frame_misses == 0),
                || "frame figures without frames".into(),
            )?;
            ensure(h.warnings & !dapf_ipc_types::warnings::ALL == 0, || {
                format!("unknown warnings {:#x}", h.warnings)
            })?;
            ensure(h.reserved == 0, || "reserved is not 0".into())?;
        }
        Ok(verdict)
    });
}

fn live_configs() -> Vec<LiveConfig> {
    let default = std::fs::read_to_string(default_toml_path()).expect("config/default.toml");
    let config = dapf_config::Config::parse(&default, "default.toml", &[]).expect("parses");
    let texts = [
        config.live_toml(),
        String::new(),
        "[apf]\nrho_m = 0.4\nalpha = 6.0\n\n[driver]\nspeed_scale = 0.5\n".to_owned(),
        "#".repeat(dapf_ipc_types::LIVE_CONFIG_TOML_LEN),
    ];
    headers()
        .into_iter()
        .zip(texts)
        .enumerate()
        .map(|(k, (header, text))| LiveConfig::new(header, k as u64 * 3, &text).expect("fits"))
        .collect()
}

#[test]
fn wire_live_config() {
    let plain = live_config_layout();
    fuzz_wire("wire_live_config", &plain, &live_configs(), |c| {
        let verdict = validated(&plain.layout, || c.validate())?;
        if let Err(e) = c.toml() {
            check_rejection(&plain.layout, &e, false)?;
        }
        if verdict == Verdict::Accepted {
            let text = c.toml().map_err(|e| format!("accepted, but {e}"))?;
            let len = c.toml_len as usize;
            ensure(text.len() == len, || "toml() is not toml_len long".into())?;
            ensure(c.toml[len..].iter().all(|&b| b == 0), || {
                "bytes after the text".into()
            })?;
            ensure(c.reserved == 0, || "reserved is not 0".into())?;
            let rebuilt = LiveConfig::new(c.header, c.generation, text);
            ensure(rebuilt.as_ref() == Ok(c), || {
                "LiveConfig::new of its text gives another value".into()
            })?;
        }
        Ok(verdict)
    });
}

// ---------------------------------------------------------------------------------------
// The TOML schema: mutations of config/default.toml.
// ---------------------------------------------------------------------------------------

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn default_toml_path() -> PathBuf {
    root().join("config/default.toml")
}

/// Ways `dapf_config` fell short of naming a key and its line, which this fuzzer found
/// (all fixed since); each is a failure, named so that a regression says which one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ConfigGap {
    /// A top-level key whose value is not a table (`x = 1` above the first `[table]`):
    /// "fuzz.toml:1: invalid type: integer `1`, expected a map", no key, line 1.
    TopLevelValue,
    /// An integer above `i64::MAX`: "fuzz.toml:1: u64 value was too large", no key, line 1.
    IntegerTooLarge,
    /// A key the file does not spell out (a default: `processes.apf.backoff_max_ms` beside a
    /// zero `backoff_initial_ms`, `task.waypoints[0]` of the default waypoints): no line,
    /// although `line_of_key` promises its longest existing prefix's.
    AbsentKeyNoLine,
}

/// Outcome of one configuration text: accepted, rejected, or rejected with a known gap
/// (and the error's message).
fn check_config(
    text: &str,
    file: &str,
    schemas: &[dapf_config::SectionSchema],
) -> Result<(Verdict, Option<(ConfigGap, String)>), String> {
    let syntax_ok = toml::de::DeTable::parse(text).is_ok();
    let e = match dapf_config::Config::parse(text, file, schemas) {
        Ok(config) => {
            ensure(syntax_ok, || "the text is not TOML".into())?;
            config
                .start_order()
                .map_err(|e| format!("accepted, but no start order: {e}"))?;
            let live = config.live_toml();
            LiveConfig::new(SampleHeader::origin(1, 1), 1, &live)
                .map_err(|e| format!("accepted, but its live keys do not fit: {e}"))?;
            return Ok((Verdict::Accepted, None));
        }
        Err(e) => e,
    };
    let shown = e.to_string();
    let lines: Vec<&str> = text.split('\n').collect();
    let fail = |what: &str| Err(format!("{what}: {shown}\n({e:?})"));
    let gap = |gap: ConfigGap| Ok((Verdict::Rejected, Some((gap, shown.clone()))));
    if e.file != file || !shown.starts_with(file) {
        return fail("the error does not name the file");
    }
    if e.reason.trim().is_empty() {
        return fail("the error gives no reason");
    }
    if e.line.is_some_and(|l| l == 0 || l > lines.len()) {
        return fail("the error's line is outside the file");
    }
    if !e.key.is_empty() && !shown.contains(&e.key) {
        return fail("the message does not name the key");
    }
    if !syntax_ok {
        return match e.line {
            Some(_) => Ok((Verdict::Rejected, None)),
            None => fail("a syntax error without a line"),
        };
    }
    if e.key.is_empty() {
        if e.reason.contains("expected a map") {
            return gap(ConfigGap::TopLevelValue);
        }
        if e.reason.contains("value was too large") {
            return gap(ConfigGap::IntegerTooLarge);
        }
        return fail("a schema error names no key");
    }
    let Some(line) = e.line else {
        return gap(ConfigGap::AbsentKeyNoLine);
    };
    // The line holds the key (or, for a key written as a table or a dotted key, one of its
    // parts), or lies in the key's multi-line value: the key is on a line above it, below
    // the nearest table header.
    let parts: Vec<&str> = e
        .key
        .split('.')
        .map(|part| part.split('[').next().unwrap_or(part))
        .collect();
    for text_of_line in lines[..line].iter().rev() {
        if parts.iter().any(|part| text_of_line.contains(part)) {
            return Ok((Verdict::Rejected, None));
        }
        let t = text_of_line.trim_start().trim_start_matches('[');
        if text_of_line.trim_start().starts_with('[')
            && t.starts_with(|c: char| c.is_ascii_alphabetic() || c == '"')
        {
            break;
        }
    }
    fail(&format!(
        "line {line} ({:?}) is not the key's",
        lines[line - 1]
    ))
}

#[test]
fn toml_schema() {
    let default = std::fs::read_to_string(default_toml_path()).expect("config/default.toml");
    // Beside config/default.toml, so that a mutated `urdf = "robots/…"` finds its file.
    let file = root().join("config/fuzz.toml").display().to_string();
    let file = file.as_str();
    let compact: String = default
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .map(|l| format!("{l}\n"))
        .collect();
    let seeds = [default.as_str(), compact.as_str()];
    let schemas = &dapf_scenario::SCHEMAS;
    assert_eq!(
        check_config(&default, file, schemas),
        Ok((Verdict::Accepted, None))
    );
    // What one valid file costs: parsing, every schema, and the task plan (IK + Ruckig).
    let start = Instant::now();
    for _ in 0..20 {
        assert!(dapf_config::Config::parse(&default, file, schemas).is_ok());
    }
    println!(
        "fuzz toml_schema: config/default.toml parses and plans in {:.2} ms",
        start.elapsed().as_secs_f64() * 1e3 / 20.0
    );
    fuzz(
        "toml_schema",
        Show::Text,
        |rng| generate_text(rng, &seeds, &TOML_GRAMMAR),
        |input| {
            let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
            let (verdict, gap) = check_config(text, file, schemas)?;
            if let Some((gap, shown)) = gap {
                return Err(format!("{gap:?} (see ConfigGap in tests/fuzz.rs): {shown}"));
            }
            Ok(verdict)
        },
    );
}

// ---------------------------------------------------------------------------------------
// URDF loading.
// ---------------------------------------------------------------------------------------

const URDF_ORIGIN: &str = "fuzz.urdf";

/// A small chain that is not a UR arm: the decoupled model refuses it.
const TINY_URDF: &str = r#"<robot name="tiny">
  <link name="a"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  <link name="b"><collision><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.2 0.3"/></geometry></collision></link>
  <link name="c"/>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
  <joint name="j2" type="continuous"><parent link="b"/><child link="c"/>
    <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit velocity="2" effort="1"/></joint>
</robot>
"#;

fn check_urdf(text: &str) -> Result<Verdict, String> {
    // Every eighth input names its tip link.
    let tip = text.len().is_multiple_of(8).then_some("flange");
    let model = match Model::from_urdf_str(text, URDF_ORIGIN, tip) {
        Ok(model) => model,
        Err(e) => {
            let shown = e.to_string();
            if shown.trim().is_empty() {
                return Err(format!("an empty error: {e:?}"));
            }
            if matches!(
                e,
                dapf_kinematics::ModelBuildError::UrdfParse { .. }
                    | dapf_kinematics::ModelBuildError::UrdfChain { .. }
            ) && !shown.starts_with(URDF_ORIGIN)
            {
                return Err(format!("a URDF error does not name its source: {shown}"));
            }
            return Ok(Verdict::Rejected);
        }
    };
    let n = model.dof();
    ensure((1..=dapf_kinematics::MAX_JOINTS).contains(&n), || {
        format!("{n} joints")
    })?;
    for j in model.joints() {
        let l = &j.limits;
        ensure(!(l.lower_rad.is_nan() || l.upper_rad.is_nan()), || {
            format!("joint {}: NaN limits", j.name)
        })?;
        ensure(l.lower_rad <= l.upper_rad, || {
            format!("joint {}: limits", j.name)
        })?;
        ensure(
            l.velocity_rad_s.is_finite() && l.velocity_rad_s > 0.0,
            || format!("joint {}: velocity {}", j.name, l.velocity_rad_s),
        )?;
    }
    if let Err(e) = BodyModel::from_urdf_str(text, URDF_ORIGIN, &model) {
        ensure(!e.to_string().trim().is_empty(), || {
            format!("an empty body error: {e:?}")
        })?;
    }
    if let Err(e) = DecoupledModel::new(&model) {
        ensure(!e.to_string().trim().is_empty(), || {
            format!("an empty decoupling error: {e:?}")
        })?;
    }
    let q: Vec<f64> = model
        .joints()
        .iter()
        .map(|j| {
            let (lo, hi) = (j.limits.lower_rad, j.limits.upper_rad);
            if lo.is_finite() && hi.is_finite() {
                lo / 2.0 + hi / 2.0
            } else {
                0.0_f64.clamp(lo, hi)
            }
        })
        .collect();
    let mut ws = Workspace::new(&model);
    if let Err(e) = forward_kinematics(&model, &mut ws, &q) {
        ensure(!e.to_string().trim().is_empty(), || {
            format!("an empty FK error: {e:?}")
        })?;
    }
    Ok(Verdict::Accepted)
}

#[test]
fn urdf_loading() {
    let ur10e = std::fs::read_to_string(root().join("config/robots/ur10e.urdf")).expect("urdf");
    let ur_model = dapf_kinematics::builtin("ur10e").expect("built-in UR10e");
    let body = BodyModel::builtin("ur10e", &ur_model).expect("built-in body");
    let generated = body.to_urdf(&ur_model);
    let seeds = [
        ur10e.as_str(),
        dapf_kinematics::SUPSI_URDF,
        TINY_URDF,
        generated.as_str(),
    ];
    for s in seeds {
        assert_eq!(check_urdf(s), Ok(Verdict::Accepted));
    }
    fuzz(
        "urdf_loading",
        Show::Text,
        |rng| generate_text(rng, &seeds, &XML_GRAMMAR),
        |input| {
            let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
            check_urdf(text)
        },
    );
}

// ---------------------------------------------------------------------------------------
// PNG replay input.
// ---------------------------------------------------------------------------------------

const PNG_W: u32 = 16;
const PNG_H: u32 = 12;
const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffff_u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1_u32, 0_u32);
    for &x in bytes {
        a = (a + u32::from(x)) % 65_521;
        b = (b + a) % 65_521;
    }
    (b << 16) | a
}

/// A zlib stream of stored (uncompressed) deflate blocks: raw scanlines reach the PNG
/// decoder's filters unchanged.
fn zlib_stored(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0x78, 0x01];
    let chunks: Vec<&[u8]> = if data.is_empty() {
        vec![&[]]
    } else {
        data.chunks(65_535).collect()
    };
    for (i, c) in chunks.iter().enumerate() {
        out.push(u8::from(i + 1 == chunks.len()));
        let len = c.len() as u16;
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&(!len).to_le_bytes());
        out.extend_from_slice(c);
    }
    out.extend_from_slice(&adler32(data).to_be_bytes());
    out
}

/// One PNG chunk: type and data; written with its length and CRC.
#[derive(Clone)]
struct Chunk {
    kind: [u8; 4],
    data: Vec<u8>,
}

fn write_chunks(chunks: &[Chunk]) -> Vec<u8> {
    let mut out = PNG_SIGNATURE.to_vec();
    for c in chunks {
        out.extend_from_slice(&(c.data.len() as u32).to_be_bytes());
        let mut body = c.kind.to_vec();
        body.extend_from_slice(&c.data);
        out.extend_from_slice(&body);
        out.extend_from_slice(&crc32(&body).to_be_bytes());
    }
    out
}

/// The chunks of a PNG file, if it is one with well-formed chunk framing.
fn read_chunks(bytes: &[u8]) -> Option<Vec<Chunk>> {
    let mut rest = bytes.strip_prefix(&PNG_SIGNATURE)?;
    let mut chunks = Vec::new();
    while rest.len() >= 12 {
        let len = u32::from_be_bytes(rest[..4].try_into().ok()?) as usize;
        if rest.len() < 12 + len {
            return None;
        }
        chunks.push(Chunk {
            kind: rest[4..8].try_into().ok()?,
            data: rest[8..8 + len].to_vec(),
        });
        rest = &rest[12 + len..];
    }
    Some(chunks)
}

fn ihdr(width: u32, height: u32, depth: u8, color: u8, interlace: u8) -> Chunk {
    let mut data = width.to_be_bytes().to_vec();
    data.extend_from_slice(&height.to_be_bytes());
    data.extend_from_slice(&[depth, color, 0, 0, interlace]);
    Chunk {
        kind: *b"IHDR",
        data,
    }
}

/// A PNG whose scanlines are given raw (filter byte + pixels per row), zlib-stored.
fn synthesize_png(rng: &mut Rng) -> Vec<u8> {
    let (mut w, mut h) = (PNG_W, PNG_H);
    if rng.one_in(4) {
        w = *rng.pick(&[0, 1, PNG_W - 1, PNG_W + 1, 8193, u32::MAX, 1 << 31]);
    }
    if rng.one_in(4) {
        h = *rng.pick(&[0, 1, PNG_H - 1, PNG_H + 1, 8193, u32::MAX, 1 << 31]);
    }
    let (depth, color) = if rng.one_in(4) {
        (
            *rng.pick(&[1, 2, 4, 8, 16, 0, 3, 255]),
            *rng.pick(&[0, 2, 3, 4, 6, 1, 7]),
        )
    } else if rng.one_in(3) {
        (8, 2)
    } else {
        (16, 0)
    };
    let interlace = if rng.one_in(6) { rng.below(3) as u8 } else { 0 };
    let channels = match color {
        2 => 3,
        4 => 2,
        6 => 4,
        _ => 1,
    };
    let row_bytes = (PNG_W as usize * channels * usize::from(depth.max(1))).div_ceil(8);
    let rows = PNG_H as usize + rng.below(3) - 1;
    let mut raw = Vec::new();
    for _ in 0..rows {
        let filter = if rng.one_in(4) {
            rng.byte()
        } else {
            rng.below(5) as u8
        };
        raw.push(filter);
        raw.extend(rng.bytes(row_bytes));
    }
    for _ in 0..rng.below(3) {
        mutate_bytes(rng, &mut raw, &[], &[]);
    }
    let zlib = zlib_stored(&raw);
    let mut chunks = vec![ihdr(w, h, depth, color, interlace)];
    if color == 3 || rng.one_in(8) {
        chunks.push(Chunk {
            kind: *b"PLTE",
            data: {
                let n = 3 * rng.below(300);
                rng.bytes(n)
            },
        });
    }
    // The image data in one or several IDAT chunks.
    let split = rng.range(1, 4);
    for part in zlib.chunks(zlib.len().div_ceil(split)) {
        chunks.push(Chunk {
            kind: *b"IDAT",
            data: part.to_vec(),
        });
    }
    chunks.push(Chunk {
        kind: *b"IEND",
        data: Vec::new(),
    });
    write_chunks(&chunks)
}

/// A chunk-level mutation with correct CRCs, or `None` when `file` has no chunk framing.
fn mutate_chunks(rng: &mut Rng, file: &[u8]) -> Option<Vec<u8>> {
    let mut chunks = read_chunks(file)?;
    if chunks.is_empty() {
        return None;
    }
    let i = rng.below(chunks.len());
    match rng.below(8) {
        // An IHDR field set to an interesting value.
        0 | 1 => {
            if let Some(c) = chunks.iter_mut().find(|c| &c.kind == b"IHDR") {
                if c.data.len() >= 13 {
                    match rng.below(4) {
                        0 => {
                            let v = *rng.pick(INTERESTING_U64) as u32;
                            c.data[..4].copy_from_slice(&v.to_be_bytes());
                        }
                        1 => {
                            let v = *rng.pick(INTERESTING_U64) as u32;
                            c.data[4..8].copy_from_slice(&v.to_be_bytes());
                        }
                        _ => {
                            let k = rng.range(8, 12);
                            c.data[k] = *rng.pick(&[0, 1, 2, 3, 4, 6, 7, 8, 16, 255]);
                        }
                    }
                }
            }
        }
        // A chunk's data mutated.
        2 | 3 => {
            for _ in 0..rng.stack(4) {
                mutate_bytes(rng, &mut chunks[i].data, &[], &[]);
            }
        }
        // A chunk deleted, duplicated or moved.
        4 => {
            chunks.remove(i);
        }
        5 => {
            let c = chunks[i].clone();
            chunks.insert(rng.below(chunks.len() + 1), c);
        }
        6 => {
            let c = chunks.remove(i);
            chunks.insert(rng.below(chunks.len() + 1), c);
        }
        // A chunk inserted.
        _ => {
            let kind = *rng.pick(&[
                *b"PLTE", *b"tRNS", *b"tEXt", *b"IEND", *b"IDAT", *b"ABCD", *b"gAMA", *b"acTL",
                *b"fcTL", *b"sBIT",
            ]);
            let n = *rng.pick(&[0, 1, 4, 13, 256]);
            chunks.insert(
                rng.below(chunks.len() + 1),
                Chunk {
                    kind,
                    data: rng.bytes(n),
                },
            );
        }
    }
    let mut out = write_chunks(&chunks);
    if rng.one_in(10) {
        // A length field claiming far more than there is.
        let at = 8 + 12 + 13;
        if out.len() >= at + 4 {
            let v = *rng.pick(&[0x7fff_ffff_u32, u32::MAX, 1 << 20]);
            out[at..at + 4].copy_from_slice(&v.to_be_bytes());
        }
    }
    Some(out)
}

/// Files the target writes and replays, removed at the end.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Which file of a replay directory a PNG input is, the first byte of the input.
#[derive(Debug, Clone, Copy)]
enum PngRole {
    /// The depth file, alone.
    Depth,
    /// The depth file, beside a valid colour file.
    DepthWithColor,
    /// The colour file, beside a valid depth file.
    Color,
}

impl PngRole {
    fn from_byte(b: u8) -> Self {
        match b % 4 {
            0 | 1 => PngRole::Depth,
            2 => PngRole::DepthWithColor,
            _ => PngRole::Color,
        }
    }
}

fn check_png(
    dir: &Path,
    cfg: &CameraConfig,
    valid_color: &[u8],
    valid_depth: &[u8],
    input: &[u8],
) -> Result<Verdict, String> {
    let (role, file) = input.split_first().ok_or("empty input")?;
    let role = PngRole::from_byte(*role);
    let depth_path = dir.join("depth_000000.png");
    let color_path = dir.join("color_000000.png");
    let write = |p: &Path, b: &[u8]| std::fs::write(p, b).map_err(|e| format!("{e}"));
    let _ = std::fs::remove_file(&color_path);
    match role {
        PngRole::Depth => write(&depth_path, file)?,
        PngRole::DepthWithColor => {
            write(&depth_path, file)?;
            write(&color_path, valid_color)?;
        }
        PngRole::Color => {
            write(&depth_path, valid_depth)?;
            write(&color_path, file)?;
        }
    }
    let depth_read = read_depth_png(&depth_path, PNG_W, PNG_H);
    match &depth_read {
        Ok(d) => ensure(d.len() == (PNG_W * PNG_H) as usize, || {
            format!("{} depth values", d.len())
        })?,
        Err(e) => {
            let shown = e.to_string();
            if e.path != depth_path
                || e.reason.trim().is_empty()
                || !shown.starts_with(&depth_path.display().to_string())
            {
                return Err(format!(
                    "the read error does not name the file and reason: {shown}"
                ));
            }
        }
    }
    let names_a_file = |shown: &str| {
        shown.contains(&depth_path.display().to_string())
            || shown.contains(&color_path.display().to_string())
    };
    let mut source = match ReplaySource::open(cfg) {
        Ok(source) => source,
        Err(e) => {
            let shown = e.to_string();
            if !matches!(e, ReplayOpenError::Format { .. }) || !names_a_file(&shown) {
                return Err(format!(
                    "the open error does not name the file: {shown} ({e:?})"
                ));
            }
            return Ok(Verdict::Rejected);
        }
    };
    let n = cfg.pixels();
    let (mut depth, mut color) = (vec![0_u16; n], vec![0_u8; 3 * n]);
    match source.step(FrameOut::new(&mut depth, &mut color)) {
        Ok(_) => {
            if let Ok(d) = &depth_read {
                ensure(*d == depth, || {
                    "the replay and read_depth_png disagree".into()
                })?;
            } else {
                return Err("the replay decoded a depth file read_depth_png refuses".into());
            }
            Ok(Verdict::Accepted)
        }
        Err(CameraStepError::Read { path, reason }) => {
            if reason.trim().is_empty() || !names_a_file(&path) {
                return Err(format!(
                    "the step error does not name the file: {path}: {reason}"
                ));
            }
            if matches!(role, PngRole::Depth) && depth_read.is_ok() {
                return Err(format!(
                    "the replay refuses a depth file read_depth_png reads: {reason}"
                ));
            }
            Ok(Verdict::Rejected)
        }
        Err(e) => Err(format!("an unexpected step error: {e}")),
    }
}

#[test]
fn png_replay() {
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-png-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let scratch = Scratch(dir.clone());
    let n = (PNG_W * PNG_H) as usize;
    let depth: Vec<u16> = (0..n).map(|i| (i * 257 % 65_536) as u16).collect();
    let color: Vec<u8> = (0..3 * n).map(|i| (i * 7) as u8).collect();
    let seed_dir = dir.join("seeds");
    std::fs::create_dir_all(&seed_dir).expect("seed dir");
    write_frame_png(&seed_dir, 0, PNG_W, PNG_H, &depth, Some(&color)).expect("seed frame");
    write_frame_png(&seed_dir, 1, PNG_H, PNG_W, &depth, None).expect("rotated seed frame");
    let read = |name: &str| std::fs::read(seed_dir.join(name)).expect("seed file");
    let valid_depth = read("depth_000000.png");
    let valid_color = read("color_000000.png");
    let rotated = read("depth_000001.png");
    let seeds = [valid_depth.clone(), valid_color.clone(), rotated];
    let corpus: Vec<&[u8]> = seeds.iter().map(Vec::as_slice).collect();
    let replay_dir = dir.join("replay");
    std::fs::create_dir_all(&replay_dir).expect("replay dir");
    let mut cfg = CameraConfig {
        source: SourceKind::Replay,
        width: PNG_W,
        height: PNG_H,
        fx: 20.0,
        fy: 20.0,
        cx: 8.0,
        cy: 6.0,
        ..CameraConfig::default()
    };
    cfg.replay.dir = replay_dir.clone();
    let check = |input: &[u8]| check_png(&replay_dir, &cfg, &valid_color, &valid_depth, input);
    for role in [0, 2] {
        let mut input = vec![role];
        input.extend_from_slice(&valid_depth);
        assert_eq!(check(&input), Ok(Verdict::Accepted));
    }
    fuzz(
        "png_replay",
        Show::Hex,
        |rng| {
            let role = rng.byte();
            let seed = match PngRole::from_byte(role) {
                PngRole::Color => &seeds[1],
                _ if rng.one_in(8) => &seeds[2],
                _ => &seeds[0],
            };
            let file = match rng.below(10) {
                0 => synthesize_png(rng),
                1 if rng.one_in(2) => {
                    let mut f = PNG_SIGNATURE.to_vec();
                    let n = rng.below(256);
                    f.extend(rng.bytes(n));
                    f
                }
                1 => {
                    let n = rng.below(256);
                    rng.bytes(n)
                }
                2..=5 => {
                    let mut f = seed.clone();
                    for _ in 0..rng.stack(3) {
                        f = mutate_chunks(rng, &f).unwrap_or(f);
                    }
                    f
                }
                _ => {
                    let mut f = seed.clone();
                    for _ in 0..rng.stack(6) {
                        mutate_bytes(rng, &mut f, &corpus, &[&PNG_SIGNATURE, b"IDAT", b"IEND"]);
                    }
                    f
                }
            };
            let mut input = vec![role];
            input.extend(file);
            input
        },
        check,
    );
    drop(scratch);
}
