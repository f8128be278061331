//! Recorded frames: a directory of `depth_%06d.png` (16-bit greyscale, depth units) and,
//! optionally, `color_%06d.png` (8-bit RGB) files, played back in index order, and the
//! writer that records them.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use dapf_depth_space::Camera;
use dapf_scene::BufferSizeError;

use crate::config::{CameraConfig, CameraConfigError};
use crate::sim::{check_out, CameraStepError, FrameInfo, FrameOut};

/// Why [`ReplaySource::open`] failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayOpenError {
    /// The camera keys are invalid.
    #[error(transparent)]
    Config(#[from] CameraConfigError),
    /// `camera.replay.dir` is empty.
    #[error("camera.replay.dir is empty")]
    NoDir,
    /// The directory could not be listed.
    #[error("camera.replay.dir = {path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The directory holds no `depth_*.png` file.
    #[error("camera.replay.dir = {0}: no depth_%06d.png files")]
    NoFrames(PathBuf),
    /// Some frames have a colour file and this one has none.
    #[error("{0}: missing (other frames have colour files)")]
    MissingColor(PathBuf),
    /// A file is not a PNG of the expected format or size.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the expected and found values.
        reason: String,
    },
}

/// Why [`write_frame_png`] failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayWriteError {
    /// The `depth` or `color` buffer does not have the frame's size.
    #[error(transparent)]
    BufferSize(#[from] BufferSizeError),
    /// The file could not be created.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("{path}: {reason}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        reason: String,
    },
}

/// Why [`read_depth_png`] failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: {reason}", path.display())]
pub struct PngReadError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong: I/O, decoding, or the format or size found against the expected.
    pub reason: String,
}

/// The depth file of frame `index` in `dir`.
#[must_use]
pub fn depth_path(dir: &Path, index: u64) -> PathBuf {
    dir.join(format!("depth_{index:06}.png"))
}

/// The colour file of frame `index` in `dir`.
#[must_use]
pub fn color_path(dir: &Path, index: u64) -> PathBuf {
    dir.join(format!("color_{index:06}.png"))
}

/// Writes frame `index` as `depth_%06d.png` (16-bit greyscale) and, when `color` (BGR8) is
/// given, `color_%06d.png` (8-bit RGB) into `dir`. Allocates (a recorder, not a stage).
///
/// # Errors
/// [`ReplayWriteError`] for wrongly sized buffers or I/O and encoder failures.
pub fn write_frame_png(
    dir: &Path,
    index: u64,
    width: u32,
    height: u32,
    depth: &[u16],
    color: Option<&[u8]>,
) -> Result<(), ReplayWriteError> {
    BufferSizeError::check("depth", depth.len(), 1, width, height)?;
    if let Some(c) = color {
        BufferSizeError::check("color", c.len(), 3, width, height)?;
    }
    let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    write_png(
        &depth_path(dir, index),
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )?;
    if let Some(c) = color {
        let rgb: Vec<u8> = c.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
        write_png(
            &color_path(dir, index),
            width,
            height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &rgb,
        )?;
    }
    Ok(())
}

fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), ReplayWriteError> {
    let file = File::create(path).map_err(|source| ReplayWriteError::Io {
        path: path.to_owned(),
        source,
    })?;
    let encode = |e: png::EncodingError| ReplayWriteError::Encode {
        path: path.to_owned(),
        reason: e.to_string(),
    };
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    let mut writer = encoder.write_header().map_err(encode)?;
    writer.write_image_data(data).map_err(encode)?;
    writer.finish().map_err(encode)
}

/// One recorded frame.
#[derive(Clone, Debug)]
struct Recorded {
    index: u64,
    depth: PathBuf,
    color: Option<PathBuf>,
}

/// Plays a directory of recorded frames back in index order.
#[derive(Debug)]
pub struct ReplaySource {
    camera: Camera,
    frames: Vec<Recorded>,
    next: usize,
    looping: bool,
    seq: u64,
    /// Decoder output, reused from frame to frame.
    bytes: Vec<u8>,
}

/// The frame index of `name` if it is `<prefix>_<digits>.png`.
fn frame_index(name: &str, prefix: &str) -> Option<u64> {
    let digits = name.strip_prefix(prefix)?.strip_suffix(".png")?;
    (!digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()))
        .then(|| digits.parse().ok())
        .flatten()
}

/// A PNG colour type as a user names it (`grey`, `RGB`), not its Rust name.
fn color_name(color: png::ColorType) -> &'static str {
    match color {
        png::ColorType::Grayscale => "grey",
        png::ColorType::Rgb => "RGB",
        png::ColorType::Indexed => "palette",
        png::ColorType::GrayscaleAlpha => "grey+alpha",
        png::ColorType::Rgba => "RGBA",
    }
}

/// Reads the header of `path` and checks colour type, bit depth and size.
fn open_png(
    path: &Path,
    color: png::ColorType,
    depth: png::BitDepth,
    width: u32,
    height: u32,
) -> Result<png::Reader<BufReader<File>>, String> {
    let file = File::open(path).map_err(|e| e.to_string())?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let reader = decoder.read_info().map_err(|e| e.to_string())?;
    let info = reader.info();
    if (info.color_type, info.bit_depth) != (color, depth) {
        return Err(format!(
            "is {} {}-bit, expected {} {}-bit",
            color_name(info.color_type),
            info.bit_depth as u8,
            color_name(color),
            depth as u8
        ));
    }
    if (info.width, info.height) != (width, height) {
        return Err(format!(
            "is {}x{}, camera.width x camera.height is {width}x{height}",
            info.width, info.height
        ));
    }
    Ok(reader)
}

/// Decodes the PNG at `path`, checked as in [`open_png`], into `buf`.
fn decode_png(
    path: &Path,
    color: png::ColorType,
    depth: png::BitDepth,
    width: u32,
    height: u32,
    buf: &mut [u8],
) -> Result<(), String> {
    open_png(path, color, depth, width, height)?
        .next_frame(buf)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Decodes the 16-bit greyscale `width`×`height` PNG at `path` into `depth` (raw depth
/// units, row-major), through `bytes` (2 per pixel, the decoder's output).
fn decode_depth(
    path: &Path,
    width: u32,
    height: u32,
    bytes: &mut [u8],
    depth: &mut [u16],
) -> Result<(), String> {
    let (color, bits) = (png::ColorType::Grayscale, png::BitDepth::Sixteen);
    decode_png(path, color, bits, width, height, bytes)?;
    for (d, b) in depth.iter_mut().zip(bytes.chunks_exact(2)) {
        *d = u16::from_be_bytes([b[0], b[1]]);
    }
    Ok(())
}

/// Reads a depth image: the 16-bit greyscale PNG at `path` (as [`write_frame_png`] writes
/// it), which must be `width`×`height`, as raw depth units, row-major. Allocates (a
/// loader, not a stage; [`ReplaySource`] reuses its buffers).
///
/// # Errors
/// [`PngReadError`] naming the file: it cannot be read or decoded, or it is not 16-bit
/// greyscale of that size.
pub fn read_depth_png(path: &Path, width: u32, height: u32) -> Result<Vec<u16>, PngReadError> {
    let n = width as usize * height as usize;
    let (mut bytes, mut depth) = (vec![0; 2 * n], vec![0; n]);
    decode_depth(path, width, height, &mut bytes, &mut depth).map_err(|reason| PngReadError {
        path: path.to_owned(),
        reason,
    })?;
    Ok(depth)
}

impl ReplaySource {
    /// Lists `cfg.replay.dir` and checks every file's format and size against `cfg`.
    ///
    /// # Errors
    /// [`ReplayOpenError`] naming the directory or the offending file.
    pub fn open(cfg: &CameraConfig) -> Result<Self, ReplayOpenError> {
        cfg.validate()?;
        let camera = cfg.camera().map_err(CameraConfigError::Camera)?;
        let dir = &cfg.replay.dir;
        if dir.as_os_str().is_empty() {
            return Err(ReplayOpenError::NoDir);
        }
        let io = |source| ReplayOpenError::Io {
            path: dir.clone(),
            source,
        };
        let (mut depths, mut colors) = (Vec::new(), Vec::new());
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let name = entry.map_err(io)?.file_name();
            let Some(name) = name.to_str() else { continue };
            if let Some(i) = frame_index(name, "depth_") {
                depths.push(i);
            } else if let Some(i) = frame_index(name, "color_") {
                colors.push(i);
            }
        }
        if depths.is_empty() {
            return Err(ReplayOpenError::NoFrames(dir.clone()));
        }
        depths.sort_unstable();
        colors.sort_unstable();
        let with_color = !colors.is_empty();
        let mut frames = Vec::with_capacity(depths.len());
        for index in depths {
            let depth = depth_path(dir, index);
            let color = color_path(dir, index);
            if with_color && colors.binary_search(&index).is_err() {
                return Err(ReplayOpenError::MissingColor(color));
            }
            let format = |path: &Path, reason| ReplayOpenError::Format {
                path: path.to_owned(),
                reason,
            };
            open_png(
                &depth,
                png::ColorType::Grayscale,
                png::BitDepth::Sixteen,
                cfg.width,
                cfg.height,
            )
            .map_err(|r| format(&depth, r))?;
            if with_color {
                open_png(
                    &color,
                    png::ColorType::Rgb,
                    png::BitDepth::Eight,
                    cfg.width,
                    cfg.height,
                )
                .map_err(|r| format(&color, r))?;
            }
            frames.push(Recorded {
                index,
                depth,
                color: with_color.then_some(color),
            });
        }
        Ok(Self {
            camera,
            frames,
            next: 0,
            looping: cfg.replay.looping,
            seq: 0,
            bytes: vec![0; 2 * cfg.pixels()],
        })
    }

    /// The camera model of the configuration.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Frames in the directory.
    #[must_use]
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Always false: [`ReplaySource::open`] refuses an empty directory.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The next frame, in index order, starting again after the last with
    /// `camera.replay.loop`. Without a colour file the colour image is black; labels, if
    /// asked for, are all 0. Reads the files each time (the decoder allocates a little; the
    /// pixel buffer is reused).
    ///
    /// # Errors
    /// [`CameraStepError::BufferSize`], [`CameraStepError::Read`] naming the file,
    /// [`CameraStepError::Exhausted`] after the last frame without `loop`.
    pub fn step(&mut self, out: FrameOut<'_>) -> Result<FrameInfo, CameraStepError> {
        let i = *self.camera.intrinsics();
        check_out(&out, i.width, i.height)?;
        if self.next == self.frames.len() {
            if !self.looping {
                return Err(CameraStepError::Exhausted {
                    frames: self.frames.len(),
                });
            }
            self.next = 0;
        }
        let frame = &self.frames[self.next];
        let failed = |path: &Path, reason| CameraStepError::Read {
            path: path.display().to_string(),
            reason,
        };
        let bytes = &mut self.bytes[..2 * out.depth.len()];
        decode_depth(&frame.depth, i.width, i.height, bytes, out.depth)
            .map_err(|r| failed(&frame.depth, r))?;
        match &frame.color {
            Some(path) => {
                let (color, bits) = (png::ColorType::Rgb, png::BitDepth::Eight);
                decode_png(path, color, bits, i.width, i.height, out.color)
                    .map_err(|r| failed(path, r))?;
                for px in out.color.chunks_exact_mut(3) {
                    px.swap(0, 2);
                }
            }
            None => out.color.fill(0),
        }
        if let Some(labels) = out.labels {
            labels.fill(0);
        }
        let info = FrameInfo {
            seq: self.seq,
            source_index: frame.index,
            robot_drawn: false,
            recorded: None,
        };
        self.seq += 1;
        self.next += 1;
        Ok(info)
    }
}
