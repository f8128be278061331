//! The RTDE protocol (UR's Real-Time Data Exchange, port 30004), version 2, as pure
//! encode/decode functions over caller-owned buffers: no I/O, no clock.
//!
//! A package is `uint16 size` (the whole package, header included) + `uint8 type` +
//! payload, everything big-endian. The same type byte means a request from the client and
//! a reply from the controller, with different payloads, so there is one decoder per
//! direction: [`decode_client`] (what a controller reads) and [`decode_server`] (what a
//! client reads). [`frame`] cuts packages out of a byte stream.
//!
//! | type | client → controller | controller → client |
//! |---|---|---|
//! | `V` 86 | uint16 protocol version | uint8 accepted |
//! | `v` 118 | – | uint32 major, minor, bugfix, build |
//! | `O` 79 | float64 frequency, names "a,b,c" | uint8 recipe id, types "DOUBLE,VECTOR6D" |
//! | `I` 73 | names | uint8 recipe id, types |
//! | `S` 83 / `P` 80 | – | uint8 accepted |
//! | `U` 85 | uint8 recipe id, fields (inputs) | uint8 recipe id, fields (outputs) |
//! | `M` 77 | uint8 len, message, uint8 len, source, uint8 level | the same |
//!
//! Names may carry a trailing comma (`"actual_q,"`), which is ignored. An output the
//! controller does not have is typed `NOT_FOUND`; an input another client already set up
//! is typed `IN_USE` (see [`DataType::parse_list`]).

use std::fmt;

/// The RTDE protocol version this crate speaks.
pub const PROTOCOL_VERSION: u16 = 2;
/// Bytes of the package header (size + type).
pub const HEADER_LEN: usize = 3;
/// Largest package accepted, bytes. RTDE's size field allows 65 535; no package of the
/// protocol comes near this (the longest, a recipe of every variable, is about 3 kB), so a
/// larger size is a broken or hostile stream.
pub const MAX_PACKAGE_LEN: usize = 16_384;

/// Package type bytes.
pub mod kind {
    /// `V`: request protocol version / its reply.
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    /// `v`: get the controller (URControl) version.
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    /// `M`: text message.
    pub const TEXT_MESSAGE: u8 = b'M';
    /// `U`: data package.
    pub const DATA_PACKAGE: u8 = b'U';
    /// `O`: set up the outputs (what the controller streams).
    pub const SETUP_OUTPUTS: u8 = b'O';
    /// `I`: set up the inputs (what the client writes).
    pub const SETUP_INPUTS: u8 = b'I';
    /// `S`: start streaming.
    pub const START: u8 = b'S';
    /// `P`: pause streaming.
    pub const PAUSE: u8 = b'P';
}

/// A field type of a recipe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DataType {
    /// `BOOL`, 1 byte (0 or 1).
    Bool,
    /// `UINT8`.
    Uint8,
    /// `UINT32`.
    Uint32,
    /// `UINT64`.
    Uint64,
    /// `INT32`.
    Int32,
    /// `DOUBLE` (IEEE 754 binary64).
    Double,
    /// `VECTOR3D`: 3 doubles.
    Vector3d,
    /// `VECTOR6D`: 6 doubles.
    Vector6d,
    /// `VECTOR6INT32`: 6 int32.
    Vector6Int32,
    /// `VECTOR6UINT32`: 6 uint32.
    Vector6Uint32,
}

impl DataType {
    /// Every type, in the order of the RTDE guide.
    pub const ALL: [DataType; 10] = [
        DataType::Bool,
        DataType::Uint8,
        DataType::Uint32,
        DataType::Uint64,
        DataType::Int32,
        DataType::Double,
        DataType::Vector3d,
        DataType::Vector6d,
        DataType::Vector6Int32,
        DataType::Vector6Uint32,
    ];

    /// The name on the wire (`"VECTOR6D"`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            DataType::Bool => "BOOL",
            DataType::Uint8 => "UINT8",
            DataType::Uint32 => "UINT32",
            DataType::Uint64 => "UINT64",
            DataType::Int32 => "INT32",
            DataType::Double => "DOUBLE",
            DataType::Vector3d => "VECTOR3D",
            DataType::Vector6d => "VECTOR6D",
            DataType::Vector6Int32 => "VECTOR6INT32",
            DataType::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    /// Bytes of one field of this type.
    #[must_use]
    pub const fn size(self) -> usize {
        match self {
            DataType::Bool | DataType::Uint8 => 1,
            DataType::Uint32 | DataType::Int32 => 4,
            DataType::Uint64 | DataType::Double => 8,
            DataType::Vector3d => 24,
            DataType::Vector6d => 48,
            DataType::Vector6Int32 | DataType::Vector6Uint32 => 24,
        }
    }

    /// The type named `name`, if any.
    #[must_use]
    pub fn from_name(name: &str) -> Option<DataType> {
        DataType::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The types of a setup reply ("DOUBLE,VECTOR6D"), in recipe order, into `out`
    /// (cleared first).
    ///
    /// # Errors
    /// [`RecipeError`]: a variable the controller does not have (`NOT_FOUND`), an input
    /// another client uses (`IN_USE`), or a type this crate does not know — each with
    /// the position and, when given, the name asked for at that position.
    pub fn parse_list(
        types: &str,
        names: &str,
        out: &mut Vec<DataType>,
    ) -> Result<(), RecipeError> {
        out.clear();
        let mut asked = split_names(names);
        for (index, t) in split_names(types).enumerate() {
            let name = asked.next().unwrap_or("").to_owned();
            match t {
                "NOT_FOUND" => return Err(RecipeError::NotFound { index, name }),
                "IN_USE" => return Err(RecipeError::InUse { index, name }),
                t => match DataType::from_name(t) {
                    Some(dt) => out.push(dt),
                    None => {
                        return Err(RecipeError::UnknownType {
                            index,
                            name,
                            found: t.to_owned(),
                        })
                    }
                },
            }
        }
        Ok(())
    }
}

impl fmt::Display for DataType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a setup reply does not give a usable recipe.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum RecipeError {
    /// The controller has no variable of that name.
    #[error("RTDE variable {index} ({name:?}) is NOT_FOUND on this controller")]
    NotFound {
        /// Position in the recipe, 0-based.
        index: usize,
        /// The name asked for.
        name: String,
    },
    /// Another client already writes that input.
    #[error("RTDE input {index} ({name:?}) is IN_USE by another client")]
    InUse {
        /// Position in the recipe, 0-based.
        index: usize,
        /// The name asked for.
        name: String,
    },
    /// A type name this crate does not know.
    #[error("RTDE variable {index} ({name:?}) has the unknown type {found:?}")]
    UnknownType {
        /// Position in the recipe, 0-based.
        index: usize,
        /// The name asked for.
        name: String,
        /// The type name received.
        found: String,
    },
    /// The reply's recipe id is 0 (no recipe) although every type was known.
    #[error("the controller refused the recipe (recipe id 0)")]
    Refused,
}

/// The names of a comma-separated list, without empty entries (a trailing comma) and
/// without surrounding blanks.
pub fn split_names(list: &str) -> impl Iterator<Item = &str> {
    list.split(',').map(str::trim).filter(|n| !n.is_empty())
}

/// Why bytes are not a valid package.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The size field is below the header size.
    #[error("RTDE package size {0} is below the 3-byte header")]
    Undersize(usize),
    /// The size field is above [`MAX_PACKAGE_LEN`].
    #[error("RTDE package size {0} is above the limit of {MAX_PACKAGE_LEN} bytes")]
    Oversize(usize),
    /// The bytes end before the size field says.
    #[error("RTDE package truncated: {got} of {size} bytes")]
    Truncated {
        /// Bytes present.
        got: usize,
        /// The size field.
        size: usize,
    },
    /// The type byte is not one of the protocol's for this direction.
    #[error("RTDE package type {0} ({c:?}) is not known in this direction", c = char::from(*.0))]
    UnknownType(u8),
    /// The payload does not have the length its type needs.
    #[error("RTDE package {kind:?}: payload of {got} bytes, expected {expected}")]
    BadLength {
        /// The package type, as a character.
        kind: char,
        /// Payload bytes present.
        got: usize,
        /// What the type needs (a minimum for variable-length payloads).
        expected: usize,
    },
    /// A text field is not UTF-8 (names, types, messages are ASCII on UR controllers).
    #[error("RTDE package {0:?}: text is not UTF-8")]
    NotUtf8(char),
    /// An `accepted` flag is neither 0 nor 1.
    #[error("RTDE package {kind:?}: flag byte {value}, expected 0 or 1")]
    BadFlag {
        /// The package type, as a character.
        kind: char,
        /// The byte received.
        value: u8,
    },
}

/// A package sent by a client, as the controller reads it.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientPackage<'a> {
    /// `V`: the protocol version the client wants.
    RequestProtocolVersion {
        /// 1 or 2.
        version: u16,
    },
    /// `v`.
    GetControllerVersion,
    /// `O`: stream these outputs at this rate.
    SetupOutputs {
        /// Hz (e-Series up to 500).
        frequency: f64,
        /// Comma-separated variable names.
        names: &'a str,
    },
    /// `I`: the client will write these inputs.
    SetupInputs {
        /// Comma-separated variable names.
        names: &'a str,
    },
    /// `S`.
    Start,
    /// `P`.
    Pause,
    /// `U`: input values for a recipe.
    Data {
        /// The input recipe's id.
        recipe_id: u8,
        /// The fields, in recipe order.
        fields: &'a [u8],
    },
    /// `M`.
    Text(Text<'a>),
}

/// A package sent by the controller, as a client reads it.
#[derive(Clone, Debug, PartialEq)]
pub enum ServerPackage<'a> {
    /// `V`: whether the requested protocol version is accepted.
    ProtocolVersion {
        /// Accepted.
        accepted: bool,
    },
    /// `v`: the controller's software version.
    ControllerVersion {
        /// Major (5 on e-Series, 3 on CB3).
        major: u32,
        /// Minor.
        minor: u32,
        /// Bugfix.
        bugfix: u32,
        /// Build.
        build: u32,
    },
    /// `O`: the output recipe.
    OutputSetup {
        /// Recipe id (0: refused).
        recipe_id: u8,
        /// Comma-separated types, `NOT_FOUND` for unknown names.
        types: &'a str,
    },
    /// `I`: the input recipe.
    InputSetup {
        /// Recipe id (0: refused).
        recipe_id: u8,
        /// Comma-separated types, `NOT_FOUND` / `IN_USE` where refused.
        types: &'a str,
    },
    /// `S`: streaming started.
    Started {
        /// Accepted.
        accepted: bool,
    },
    /// `P`: streaming paused.
    Paused {
        /// Accepted.
        accepted: bool,
    },
    /// `U`: output values for a recipe.
    Data {
        /// The output recipe's id.
        recipe_id: u8,
        /// The fields, in recipe order.
        fields: &'a [u8],
    },
    /// `M`.
    Text(Text<'a>),
}

/// A text message (`M`, protocol version 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Text<'a> {
    /// The message.
    pub message: &'a str,
    /// Who sent it.
    pub source: &'a str,
    /// 0 exception, 1 error, 2 warning, 3 info.
    pub level: u8,
}

/// What [`frame`] finds: `None` while the package is incomplete, else its type, payload
/// and length.
pub type Framed<'a> = Option<(u8, &'a [u8], usize)>;

/// Cuts the next package off the front of `buf`: `Ok(None)` while it is incomplete,
/// `Ok(Some((type, payload, len)))` once `len` bytes hold one.
///
/// # Errors
/// [`DecodeError::Undersize`] / [`DecodeError::Oversize`] from the size field alone (a
/// stream that gives one cannot be resynchronised: close it).
pub fn frame(buf: &[u8]) -> Result<Framed<'_>, DecodeError> {
    if buf.len() < 2 {
        return Ok(None);
    }
    let size = usize::from(u16::from_be_bytes([buf[0], buf[1]]));
    if size < HEADER_LEN {
        return Err(DecodeError::Undersize(size));
    }
    if size > MAX_PACKAGE_LEN {
        return Err(DecodeError::Oversize(size));
    }
    if buf.len() < size {
        return Ok(None);
    }
    Ok(Some((buf[2], &buf[HEADER_LEN..size], size)))
}

/// One whole package (`bytes` is exactly one package): its type and payload.
fn whole(bytes: &[u8]) -> Result<(u8, &[u8]), DecodeError> {
    match frame(bytes)? {
        Some((t, payload, len)) if len == bytes.len() => Ok((t, payload)),
        Some((_, _, len)) => Err(DecodeError::BadLength {
            kind: char::from(bytes[2]),
            got: bytes.len() - HEADER_LEN,
            expected: len - HEADER_LEN,
        }),
        None if bytes.len() < 2 => Err(DecodeError::Truncated {
            got: bytes.len(),
            size: HEADER_LEN,
        }),
        None => Err(DecodeError::Truncated {
            got: bytes.len(),
            size: usize::from(u16::from_be_bytes([bytes[0], bytes[1]])),
        }),
    }
}

fn exact(kind: u8, payload: &[u8], n: usize) -> Result<(), DecodeError> {
    if payload.len() == n {
        Ok(())
    } else {
        Err(DecodeError::BadLength {
            kind: char::from(kind),
            got: payload.len(),
            expected: n,
        })
    }
}

fn at_least(kind: u8, payload: &[u8], n: usize) -> Result<(), DecodeError> {
    if payload.len() >= n {
        Ok(())
    } else {
        Err(DecodeError::BadLength {
            kind: char::from(kind),
            got: payload.len(),
            expected: n,
        })
    }
}

/// A one-byte `accepted` payload: 0 or 1; anything else is refused, so that decoding stays
/// canonical (re-encoding a decoded package gives back its bytes).
fn flag(kind: u8, payload: &[u8]) -> Result<bool, DecodeError> {
    exact(kind, payload, 1)?;
    match payload[0] {
        0 => Ok(false),
        1 => Ok(true),
        value => Err(DecodeError::BadFlag {
            kind: char::from(kind),
            value,
        }),
    }
}

fn utf8(kind: u8, bytes: &[u8]) -> Result<&str, DecodeError> {
    std::str::from_utf8(bytes).map_err(|_| DecodeError::NotUtf8(char::from(kind)))
}

fn be_u32(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

fn decode_text(payload: &[u8]) -> Result<Text<'_>, DecodeError> {
    let k = kind::TEXT_MESSAGE;
    at_least(k, payload, 1)?;
    let n = usize::from(payload[0]);
    at_least(k, payload, 1 + n + 1)?;
    let message = utf8(k, &payload[1..1 + n])?;
    let rest = &payload[1 + n..];
    let m = usize::from(rest[0]);
    exact(k, rest, 1 + m + 1)?;
    let source = utf8(k, &rest[1..1 + m])?;
    Ok(Text {
        message,
        source,
        level: rest[1 + m],
    })
}

/// Decodes one whole package sent by a client.
///
/// # Errors
/// [`DecodeError`]; never panics, whatever the bytes.
pub fn decode_client(bytes: &[u8]) -> Result<ClientPackage<'_>, DecodeError> {
    let (t, p) = whole(bytes)?;
    Ok(match t {
        kind::REQUEST_PROTOCOL_VERSION => {
            exact(t, p, 2)?;
            ClientPackage::RequestProtocolVersion {
                version: u16::from_be_bytes([p[0], p[1]]),
            }
        }
        kind::GET_URCONTROL_VERSION => {
            exact(t, p, 0)?;
            ClientPackage::GetControllerVersion
        }
        kind::SETUP_OUTPUTS => {
            at_least(t, p, 8)?;
            let mut f = [0; 8];
            f.copy_from_slice(&p[..8]);
            ClientPackage::SetupOutputs {
                frequency: f64::from_be_bytes(f),
                names: utf8(t, &p[8..])?,
            }
        }
        kind::SETUP_INPUTS => ClientPackage::SetupInputs { names: utf8(t, p)? },
        kind::START => {
            exact(t, p, 0)?;
            ClientPackage::Start
        }
        kind::PAUSE => {
            exact(t, p, 0)?;
            ClientPackage::Pause
        }
        kind::DATA_PACKAGE => {
            at_least(t, p, 1)?;
            ClientPackage::Data {
                recipe_id: p[0],
                fields: &p[1..],
            }
        }
        kind::TEXT_MESSAGE => ClientPackage::Text(decode_text(p)?),
        other => return Err(DecodeError::UnknownType(other)),
    })
}

/// Decodes one whole package sent by the controller.
///
/// # Errors
/// [`DecodeError`]; never panics, whatever the bytes.
pub fn decode_server(bytes: &[u8]) -> Result<ServerPackage<'_>, DecodeError> {
    let (t, p) = whole(bytes)?;
    Ok(match t {
        kind::REQUEST_PROTOCOL_VERSION => ServerPackage::ProtocolVersion {
            accepted: flag(t, p)?,
        },
        kind::GET_URCONTROL_VERSION => {
            exact(t, p, 16)?;
            ServerPackage::ControllerVersion {
                major: be_u32(&p[0..4]),
                minor: be_u32(&p[4..8]),
                bugfix: be_u32(&p[8..12]),
                build: be_u32(&p[12..16]),
            }
        }
        kind::SETUP_OUTPUTS => {
            at_least(t, p, 1)?;
            ServerPackage::OutputSetup {
                recipe_id: p[0],
                types: utf8(t, &p[1..])?,
            }
        }
        kind::SETUP_INPUTS => {
            at_least(t, p, 1)?;
            ServerPackage::InputSetup {
                recipe_id: p[0],
                types: utf8(t, &p[1..])?,
            }
        }
        kind::START => ServerPackage::Started {
            accepted: flag(t, p)?,
        },
        kind::PAUSE => ServerPackage::Paused {
            accepted: flag(t, p)?,
        },
        kind::DATA_PACKAGE => {
            at_least(t, p, 1)?;
            ServerPackage::Data {
                recipe_id: p[0],
                fields: &p[1..],
            }
        }
        kind::TEXT_MESSAGE => ServerPackage::Text(decode_text(p)?),
        other => return Err(DecodeError::UnknownType(other)),
    })
}

/// Why a package cannot be encoded.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// The package would exceed [`MAX_PACKAGE_LEN`].
    #[error("RTDE package of {0} bytes exceeds the limit of {MAX_PACKAGE_LEN}")]
    TooLong(usize),
    /// A text field of a text message is longer than 255 bytes.
    #[error("RTDE text field of {0} bytes exceeds 255")]
    TextTooLong(usize),
}

/// Appends a package of type `t` whose payload `body` writes, fixing the size field.
fn package(
    out: &mut Vec<u8>,
    t: u8,
    body: impl FnOnce(&mut Vec<u8>) -> Result<(), EncodeError>,
) -> Result<(), EncodeError> {
    let start = out.len();
    out.extend_from_slice(&[0, 0, t]);
    body(out)?;
    let len = out.len() - start;
    if len > MAX_PACKAGE_LEN {
        out.truncate(start);
        return Err(EncodeError::TooLong(len));
    }
    out[start..start + 2].copy_from_slice(&(len as u16).to_be_bytes());
    Ok(())
}

fn text_body(out: &mut Vec<u8>, text: &Text<'_>) -> Result<(), EncodeError> {
    for field in [text.message, text.source] {
        let n = u8::try_from(field.len()).map_err(|_| EncodeError::TextTooLong(field.len()))?;
        out.push(n);
        out.extend_from_slice(field.as_bytes());
    }
    out.push(text.level);
    Ok(())
}

/// Appends the encoding of a client package to `out`.
///
/// # Errors
/// [`EncodeError`]; `out` is unchanged then.
pub fn encode_client(pkg: &ClientPackage<'_>, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    let start = out.len();
    let r = match pkg {
        ClientPackage::RequestProtocolVersion { version } => {
            package(out, kind::REQUEST_PROTOCOL_VERSION, |o| {
                o.extend_from_slice(&version.to_be_bytes());
                Ok(())
            })
        }
        ClientPackage::GetControllerVersion => {
            package(out, kind::GET_URCONTROL_VERSION, |_| Ok(()))
        }
        ClientPackage::SetupOutputs { frequency, names } => {
            package(out, kind::SETUP_OUTPUTS, |o| {
                o.extend_from_slice(&frequency.to_be_bytes());
                o.extend_from_slice(names.as_bytes());
                Ok(())
            })
        }
        ClientPackage::SetupInputs { names } => package(out, kind::SETUP_INPUTS, |o| {
            o.extend_from_slice(names.as_bytes());
            Ok(())
        }),
        ClientPackage::Start => package(out, kind::START, |_| Ok(())),
        ClientPackage::Pause => package(out, kind::PAUSE, |_| Ok(())),
        ClientPackage::Data { recipe_id, fields } => package(out, kind::DATA_PACKAGE, |o| {
            o.push(*recipe_id);
            o.extend_from_slice(fields);
            Ok(())
        }),
        ClientPackage::Text(text) => package(out, kind::TEXT_MESSAGE, |o| text_body(o, text)),
    };
    if r.is_err() {
        out.truncate(start);
    }
    r
}

/// Appends the encoding of a controller package to `out`.
///
/// # Errors
/// [`EncodeError`]; `out` is unchanged then.
pub fn encode_server(pkg: &ServerPackage<'_>, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    let start = out.len();
    let flag = |o: &mut Vec<u8>, b: bool| {
        o.push(u8::from(b));
        Ok(())
    };
    let r = match pkg {
        ServerPackage::ProtocolVersion { accepted } => {
            package(out, kind::REQUEST_PROTOCOL_VERSION, |o| flag(o, *accepted))
        }
        ServerPackage::ControllerVersion {
            major,
            minor,
            bugfix,
            build,
        } => package(out, kind::GET_URCONTROL_VERSION, |o| {
            for v in [major, minor, bugfix, build] {
                o.extend_from_slice(&v.to_be_bytes());
            }
            Ok(())
        }),
        ServerPackage::OutputSetup { recipe_id, types } => package(out, kind::SETUP_OUTPUTS, |o| {
            o.push(*recipe_id);
            o.extend_from_slice(types.as_bytes());
            Ok(())
        }),
        ServerPackage::InputSetup { recipe_id, types } => package(out, kind::SETUP_INPUTS, |o| {
            o.push(*recipe_id);
            o.extend_from_slice(types.as_bytes());
            Ok(())
        }),
        ServerPackage::Started { accepted } => package(out, kind::START, |o| flag(o, *accepted)),
        ServerPackage::Paused { accepted } => package(out, kind::PAUSE, |o| flag(o, *accepted)),
        ServerPackage::Data { recipe_id, fields } => package(out, kind::DATA_PACKAGE, |o| {
            o.push(*recipe_id);
            o.extend_from_slice(fields);
            Ok(())
        }),
        ServerPackage::Text(text) => package(out, kind::TEXT_MESSAGE, |o| text_body(o, text)),
    };
    if r.is_err() {
        out.truncate(start);
    }
    r
}

/// Why a data package's fields do not match their recipe.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "RTDE data package of recipe {recipe_id}: {got} bytes of fields, the recipe needs {expected}"
)]
pub struct FieldsError {
    /// The recipe.
    pub recipe_id: u8,
    /// Bytes present.
    pub got: usize,
    /// Bytes the recipe's types need.
    pub expected: usize,
}

/// The byte offset of each field of a recipe's data package (after the recipe id), and
/// the fields' total size.
#[must_use]
pub fn offsets(types: &[DataType], out: &mut Vec<usize>) -> usize {
    out.clear();
    let mut at = 0;
    for t in types {
        out.push(at);
        at += t.size();
    }
    at
}

/// Reads field values from a data package's fields (big-endian). Each reader takes the
/// field's bytes, `fields[offset..offset + size]`; the caller checks the total length
/// against [`offsets`] once per package.
pub mod field {
    /// A `DOUBLE`.
    #[must_use]
    pub fn f64_at(fields: &[u8], at: usize) -> f64 {
        let mut b = [0; 8];
        b.copy_from_slice(&fields[at..at + 8]);
        f64::from_be_bytes(b)
    }

    /// A `VECTOR6D`.
    #[must_use]
    pub fn vec6_at(fields: &[u8], at: usize) -> [f64; 6] {
        std::array::from_fn(|i| f64_at(fields, at + 8 * i))
    }

    /// An `INT32`.
    #[must_use]
    pub fn i32_at(fields: &[u8], at: usize) -> i32 {
        i32::from_be_bytes([fields[at], fields[at + 1], fields[at + 2], fields[at + 3]])
    }

    /// A `UINT32`.
    #[must_use]
    pub fn u32_at(fields: &[u8], at: usize) -> u32 {
        u32::from_be_bytes([fields[at], fields[at + 1], fields[at + 2], fields[at + 3]])
    }
}
