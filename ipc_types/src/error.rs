//! [`ValidationError`], the one error type of every `validate()`, and the checks shared by
//! the wire types.

use core::fmt;

use crate::frame::FrameEncoding;

/// Names one field of a wire type, for example `JointState.position[3]` or
/// `Pose.rotation[1][2]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Field {
    /// `Type.field`, for example `"JointState.position"`.
    pub path: &'static str,
    /// Which element of an array field, if any.
    pub index: FieldIndex,
}

/// The element of an array [`Field`] that a [`ValidationError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FieldIndex {
    /// The field is not an array, or the error is about the whole array.
    Whole,
    /// Element `[i]` of a one-dimensional array.
    Element(usize),
    /// Element `[row][column]` of a matrix.
    Matrix(usize, usize),
}

impl Field {
    /// A scalar field or a whole array, e.g. `Field::new("CameraIntrinsics.fx")`.
    #[must_use]
    pub const fn new(path: &'static str) -> Self {
        Self {
            path,
            index: FieldIndex::Whole,
        }
    }

    /// Element `index` of an array field, e.g. `Field::element("JointState.position", 3)`.
    #[must_use]
    pub const fn element(path: &'static str, index: usize) -> Self {
        Self {
            path,
            index: FieldIndex::Element(index),
        }
    }

    /// Element `[row][column]` of a matrix field.
    #[must_use]
    pub const fn matrix(path: &'static str, row: usize, column: usize) -> Self {
        Self {
            path,
            index: FieldIndex::Matrix(row, column),
        }
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.index {
            FieldIndex::Whole => write!(f, "{}", self.path),
            FieldIndex::Element(i) => write!(f, "{}[{i}]", self.path),
            FieldIndex::Matrix(r, c) => write!(f, "{}[{r}][{c}]", self.path),
        }
    }
}

/// The allowed range of a floating-point field, as carried by
/// [`ValidationError::OutOfRange`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// The value must be strictly greater than the bound.
    GreaterThan(f64),
    /// The value must be greater than or equal to the bound.
    AtLeast(f64),
    /// The value must be less than or equal to the bound.
    AtMost(f64),
    /// The value must lie in the closed interval `[min, max]`.
    Within {
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
}

impl Range {
    /// Whether `value` lies in the range (NaN never does).
    #[must_use]
    pub fn contains(&self, value: f64) -> bool {
        match *self {
            Range::GreaterThan(b) => value > b,
            Range::AtLeast(b) => value >= b,
            Range::AtMost(b) => value <= b,
            Range::Within { min, max } => (min..=max).contains(&value),
        }
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Range::GreaterThan(b) => write!(f, "> {b}"),
            Range::AtLeast(b) => write!(f, ">= {b}"),
            Range::AtMost(b) => write!(f, "<= {b}"),
            Range::Within { min, max } => write!(f, "in [{min}, {max}]"),
        }
    }
}

/// Why a sample (or a value about to become one) was rejected.
///
/// Every variant names the offending [`Field`] (or frame), carries the offending value and
/// the allowed range, and its `Display` says what is wrong, e.g.
/// `JointState.position[3] is NaN` or `CameraIntrinsics.fx = -1 must be > 0`.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// A floating-point field is NaN or infinite.
    #[error("{field} is {value}")]
    NotFinite {
        /// The field.
        field: Field,
        /// The value: NaN, `inf` or `-inf`.
        value: f64,
    },
    /// A finite floating-point field lies outside its allowed range.
    #[error("{field} = {value} must be {allowed}")]
    OutOfRange {
        /// The field.
        field: Field,
        /// The value found.
        value: f64,
        /// The range it must lie in.
        allowed: Range,
    },
    /// An integer field lies outside `[min, max]`.
    #[error("{field} = {value} must be in [{min}, {max}]")]
    IntegerOutOfRange {
        /// The field.
        field: Field,
        /// The value found.
        value: u64,
        /// Smallest allowed value.
        min: u64,
        /// Largest allowed value.
        max: u64,
    },
    /// A joint slot at or past `n_joints` holds a value other than 0.
    #[error("{field} = {value} must be 0: only the first {n_joints} joint slots are used")]
    UnusedSlotNotZero {
        /// The field and slot.
        field: Field,
        /// The value found.
        value: f64,
        /// The sample's `n_joints`.
        n_joints: u32,
    },
    /// A rotation matrix is not orthonormal: some element of `R·Rᵀ − I` exceeds the
    /// tolerance.
    #[error("{field} is not orthonormal: max |R·Rᵀ − I| = {error:e} exceeds {tolerance:e}")]
    NotOrthonormal {
        /// The rotation field.
        field: Field,
        /// The largest absolute element of `R·Rᵀ − I`.
        error: f64,
        /// The allowed maximum, [`crate::ROTATION_TOLERANCE`].
        tolerance: f64,
    },
    /// A rotation matrix is orthonormal but its determinant is not +1 (a reflection).
    #[error("{field} has determinant {determinant}, must be +1 within {tolerance:e}")]
    NotRightHanded {
        /// The rotation field.
        field: Field,
        /// The determinant found.
        determinant: f64,
        /// The allowed deviation from +1, [`crate::ROTATION_TOLERANCE`].
        tolerance: f64,
    },
    /// An enum-like `u32` field holds a value that names no variant.
    #[error("{field} = {value} is not one of {allowed}")]
    UnknownDiscriminant {
        /// The field (or, from `TryFrom<u32>`, the enum's name).
        field: Field,
        /// The value found.
        value: u32,
        /// The known values, e.g. `"0 = Depth16, 1 = Bgr8"`.
        allowed: &'static str,
    },
    /// A bit-flag field has bits set that name no flag.
    #[error("{field} = {value:#x} has unknown bits {unknown:#x} (known: {known:#x})")]
    UnknownFlags {
        /// The field.
        field: Field,
        /// The value found.
        value: u32,
        /// The bits of `value` that name no flag.
        unknown: u32,
        /// The mask of all known flags.
        known: u32,
    },
    /// A text field is not valid UTF-8.
    #[error("{field} is not valid UTF-8 (valid up to byte {valid_up_to})")]
    InvalidUtf8 {
        /// The field.
        field: Field,
        /// Length of the longest valid UTF-8 prefix.
        valid_up_to: usize,
    },
    /// A text is longer than its fixed-size field.
    #[error("{field} is {len} bytes long, at most {max} fit")]
    TooLong {
        /// The field.
        field: Field,
        /// The length found or given, in bytes.
        len: usize,
        /// The capacity of the field, in bytes.
        max: usize,
    },
    /// A text field that must name something is empty.
    #[error("{field} is empty")]
    Empty {
        /// The field.
        field: Field,
    },
    /// A text given for a NUL-padded field contains a NUL byte.
    #[error("{field} contains a NUL byte at offset {offset}")]
    ContainsNul {
        /// The field.
        field: Field,
        /// Byte offset of the first NUL.
        offset: usize,
    },
    /// A byte after the end of a text is not 0 (text fields are NUL-padded).
    #[error("{field} = {value:#04x} must be 0: padding after the text")]
    PaddingNotZero {
        /// The field and byte offset.
        field: Field,
        /// The byte found.
        value: u8,
    },
    /// A reserved field is not 0.
    #[error("{field} = {value} must be 0 (reserved)")]
    ReservedNotZero {
        /// The field.
        field: Field,
        /// The value found.
        value: u64,
    },
    /// A sample claims to be computed from an input stamped after the sample itself.
    #[error("SampleHeader.source_stamp_ns = {source_stamp_ns} must be <= stamp_ns = {stamp_ns}")]
    SourceAfterStamp {
        /// The input's stamp.
        source_stamp_ns: u64,
        /// The sample's stamp.
        stamp_ns: u64,
    },
    /// Arrays given to a constructor have different lengths.
    #[error("{field} has {got} values, expected {expected}")]
    LengthMismatch {
        /// The field the array was meant for.
        field: Field,
        /// The length expected (that of the first array).
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A frame arrived on a service of another encoding.
    #[error("FrameHeader.encoding is {got}, expected {expected}")]
    WrongEncoding {
        /// The encoding the service carries.
        expected: FrameEncoding,
        /// The encoding in the header.
        got: FrameEncoding,
    },
    /// A frame's payload length does not match its header.
    #[error(
        "{encoding} frame payload has {got} elements, expected {expected} ({width} × {height} × {channels})"
    )]
    PayloadLength {
        /// The frame's encoding.
        encoding: FrameEncoding,
        /// Image width in pixels, from the header.
        width: u32,
        /// Image height in pixels, from the header.
        height: u32,
        /// Payload elements per pixel.
        channels: usize,
        /// `width × height × channels`.
        expected: usize,
        /// The payload length found, in elements.
        got: usize,
    },
}

impl ValidationError {
    /// The field the error is about, when it is about one field (frame-level errors
    /// return `None`).
    #[must_use]
    pub fn field(&self) -> Option<Field> {
        match *self {
            ValidationError::NotFinite { field, .. }
            | ValidationError::OutOfRange { field, .. }
            | ValidationError::IntegerOutOfRange { field, .. }
            | ValidationError::UnusedSlotNotZero { field, .. }
            | ValidationError::NotOrthonormal { field, .. }
            | ValidationError::NotRightHanded { field, .. }
            | ValidationError::UnknownDiscriminant { field, .. }
            | ValidationError::UnknownFlags { field, .. }
            | ValidationError::InvalidUtf8 { field, .. }
            | ValidationError::TooLong { field, .. }
            | ValidationError::Empty { field }
            | ValidationError::ContainsNul { field, .. }
            | ValidationError::PaddingNotZero { field, .. }
            | ValidationError::ReservedNotZero { field, .. }
            | ValidationError::LengthMismatch { field, .. } => Some(field),
            ValidationError::SourceAfterStamp { .. } => {
                Some(Field::new("SampleHeader.source_stamp_ns"))
            }
            ValidationError::WrongEncoding { .. } => Some(Field::new("FrameHeader.encoding")),
            ValidationError::PayloadLength { .. } => None,
        }
    }
}

/// Rejects NaN and infinities.
pub(crate) fn check_finite(field: Field, value: f64) -> Result<(), ValidationError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NotFinite { field, value })
    }
}

/// Rejects non-finite values and finite values outside `allowed`.
pub(crate) fn check_range(field: Field, value: f64, allowed: Range) -> Result<(), ValidationError> {
    check_finite(field, value)?;
    if allowed.contains(value) {
        Ok(())
    } else {
        Err(ValidationError::OutOfRange {
            field,
            value,
            allowed,
        })
    }
}

/// Rejects integers outside `[min, max]`.
pub(crate) fn check_integer(
    field: Field,
    value: u64,
    min: u64,
    max: u64,
) -> Result<(), ValidationError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(ValidationError::IntegerOutOfRange {
            field,
            value,
            min,
            max,
        })
    }
}

/// Rejects a reserved field that is not 0.
pub(crate) fn check_reserved(path: &'static str, value: u64) -> Result<(), ValidationError> {
    if value == 0 {
        Ok(())
    } else {
        Err(ValidationError::ReservedNotZero {
            field: Field::new(path),
            value,
        })
    }
}

/// Checks a per-joint array: the first `n_joints` entries finite and in `allowed` (when
/// given), the rest exactly 0. `n_joints` must already be checked to be in range.
pub(crate) fn check_joint_array(
    path: &'static str,
    values: &[f64],
    n_joints: u32,
    allowed: Option<Range>,
) -> Result<(), ValidationError> {
    let n = n_joints as usize;
    for (i, &value) in values.iter().enumerate() {
        let field = Field::element(path, i);
        if i < n {
            match allowed {
                Some(range) => check_range(field, value, range)?,
                None => check_finite(field, value)?,
            }
        } else if value != 0.0 {
            // NaN also lands here: `NaN != 0.0`.
            return Err(ValidationError::UnusedSlotNotZero {
                field,
                value,
                n_joints,
            });
        }
    }
    Ok(())
}
