//! Camera frames: [`FrameHeader`] (the iceoryx2 user header) and the checks of a frame's
//! slice payload.

use core::fmt;

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::*;

use crate::error::{check_integer, check_range, check_reserved, Field, Range, ValidationError};
use crate::geometry::{CameraIntrinsics, Pose, MAX_IMAGE_DIMENSION};
use crate::header::SampleHeader;

/// Pixel encoding of a frame, stored as `u32` in [`FrameHeader::encoding`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum FrameEncoding {
    /// One `u16` per pixel: depth in units of [`FrameHeader::depth_scale_m`], 0 = no
    /// measurement (or, on `scene/*`, no obstacle). Payload `[u16]` of `width × height`.
    Depth16 = 0,
    /// Three `u8` per pixel, blue, green, red. Payload `[u8]` of `width × height × 3`.
    Bgr8 = 1,
}

impl FrameEncoding {
    const ALLOWED: &'static str = "0 = Depth16, 1 = Bgr8";

    /// Payload elements per pixel: 1 for [`FrameEncoding::Depth16`], 3 for
    /// [`FrameEncoding::Bgr8`].
    #[must_use]
    pub const fn channels(self) -> usize {
        match self {
            FrameEncoding::Depth16 => 1,
            FrameEncoding::Bgr8 => 3,
        }
    }

    fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(FrameEncoding::Depth16),
            1 => Some(FrameEncoding::Bgr8),
            _ => None,
        }
    }
}

impl TryFrom<u32> for FrameEncoding {
    type Error = ValidationError;

    fn try_from(value: u32) -> Result<Self, Self::Error> {
        Self::from_u32(value).ok_or(ValidationError::UnknownDiscriminant {
            field: Field::new("FrameEncoding"),
            value,
            allowed: Self::ALLOWED,
        })
    }
}

impl From<FrameEncoding> for u32 {
    fn from(value: FrameEncoding) -> Self {
        value as u32
    }
}

impl fmt::Display for FrameEncoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FrameEncoding::Depth16 => "Depth16",
            FrameEncoding::Bgr8 => "Bgr8",
        })
    }
}

/// The user header of every frame sample; the payload is a slice of `width × height ×
/// channels` elements, row-major, with no row padding (see [`FrameEncoding`]).
///
/// Frame services (`camera/depth`, `camera/color`, `scene/obstacles`, `scene/workpieces`)
/// are iceoryx2 publish-subscribe services of `[u16]` or `[u8]` with this user header, so
/// a frame is written once into shared memory and read in place. The [`Default`] (zero
/// intrinsics) does not pass [`FrameHeader::validate`]; iceoryx2 needs it to loan samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("dapf::FrameHeader/v1")
)]
#[repr(C)]
pub struct FrameHeader {
    /// Sequence number and stamps; the stamp is the exposure time.
    pub header: SampleHeader,
    /// Intrinsics of the image, including its width and height.
    pub intrinsics: CameraIntrinsics,
    /// The camera's optical frame (z forward, x right, y down) in the robot base frame.
    pub camera_pose: Pose,
    /// Metres per depth unit, e.g. 0.001 for millimetres; > 0. Colour frames carry the
    /// scale of the depth stream they are registered to.
    pub depth_scale_m: f64,
    /// A [`FrameEncoding`] as `u32`; read it with [`FrameHeader::encoding`].
    pub encoding: u32,
    /// Reserved, must be 0.
    pub reserved: u32,
}

impl FrameHeader {
    /// The typed [`FrameHeader::encoding`].
    pub fn encoding(&self) -> Result<FrameEncoding, ValidationError> {
        FrameEncoding::from_u32(self.encoding).ok_or(ValidationError::UnknownDiscriminant {
            field: Field::new("FrameHeader.encoding"),
            value: self.encoding,
            allowed: FrameEncoding::ALLOWED,
        })
    }

    /// Payload length, in elements, that this header describes: `width × height ×
    /// channels`. Rejects an unknown encoding and a width or height outside
    /// `[1, MAX_IMAGE_DIMENSION]` (whose product could overflow).
    pub fn expected_payload_len(&self) -> Result<usize, ValidationError> {
        let channels = self.encoding()?.channels();
        let max = u64::from(MAX_IMAGE_DIMENSION);
        for (path, value) in [
            ("CameraIntrinsics.width", self.intrinsics.width),
            ("CameraIntrinsics.height", self.intrinsics.height),
        ] {
            check_integer(Field::new(path), value.into(), 1, max)?;
        }
        Ok(self.intrinsics.pixel_count() * channels)
    }

    /// Rejects a header with invalid stamps, intrinsics or pose, a non-positive depth
    /// scale, an unknown encoding or a non-zero reserved field. To check a whole frame use
    /// [`validate_depth_frame`] or [`validate_color_frame`].
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        self.intrinsics.validate()?;
        self.camera_pose.validate()?;
        check_range(
            Field::new("FrameHeader.depth_scale_m"),
            self.depth_scale_m,
            Range::GreaterThan(0.0),
        )?;
        self.encoding()?;
        check_reserved("FrameHeader.reserved", self.reserved.into())
    }

    fn validate_frame(
        &self,
        expected: FrameEncoding,
        payload_len: usize,
    ) -> Result<(), ValidationError> {
        self.validate()?;
        let got = self.encoding()?;
        if got != expected {
            return Err(ValidationError::WrongEncoding { expected, got });
        }
        let channels = expected.channels();
        let expected_len = self.intrinsics.pixel_count() * channels;
        if payload_len != expected_len {
            return Err(ValidationError::PayloadLength {
                encoding: expected,
                width: self.intrinsics.width,
                height: self.intrinsics.height,
                channels,
                expected: expected_len,
                got: payload_len,
            });
        }
        Ok(())
    }
}

/// Checks a depth frame: a valid [`FrameHeader`] with [`FrameEncoding::Depth16`] and a
/// `[u16]` payload of `payload_len == width × height` elements.
pub fn validate_depth_frame(
    header: &FrameHeader,
    payload_len: usize,
) -> Result<(), ValidationError> {
    header.validate_frame(FrameEncoding::Depth16, payload_len)
}

/// Checks a colour frame: a valid [`FrameHeader`] with [`FrameEncoding::Bgr8`] and a `[u8]`
/// payload of `payload_len == width × height × 3` bytes.
pub fn validate_color_frame(
    header: &FrameHeader,
    payload_len: usize,
) -> Result<(), ValidationError> {
    header.validate_frame(FrameEncoding::Bgr8, payload_len)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth_header() -> FrameHeader {
        FrameHeader {
            header: SampleHeader::origin(1, 1_000_000),
            intrinsics: CameraIntrinsics {
                fx: 615.0,
                fy: 615.0,
                cx: 320.0,
                cy: 240.0,
                width: 640,
                height: 480,
            },
            camera_pose: Pose {
                position: [1.0, 0.0, 1.2],
                // Optical z along base -x, optical x along base +y, optical y along base -z.
                rotation: [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
            },
            depth_scale_m: 0.001,
            encoding: FrameEncoding::Depth16.into(),
            reserved: 0,
        }
    }

    fn color_header() -> FrameHeader {
        FrameHeader {
            encoding: FrameEncoding::Bgr8.into(),
            ..depth_header()
        }
    }

    #[test]
    fn encodings_round_trip_through_u32() {
        for encoding in [FrameEncoding::Depth16, FrameEncoding::Bgr8] {
            assert_eq!(FrameEncoding::try_from(u32::from(encoding)), Ok(encoding));
        }
        let err = FrameEncoding::try_from(2).unwrap_err();
        assert_eq!(
            err.to_string(),
            "FrameEncoding = 2 is not one of 0 = Depth16, 1 = Bgr8"
        );
    }

    #[test]
    fn valid_frames_pass() {
        let depth = depth_header();
        assert_eq!(depth.validate(), Ok(()));
        assert_eq!(depth.encoding(), Ok(FrameEncoding::Depth16));
        assert_eq!(depth.expected_payload_len(), Ok(640 * 480));
        assert_eq!(validate_depth_frame(&depth, 640 * 480), Ok(()));

        let color = color_header();
        assert_eq!(color.expected_payload_len(), Ok(640 * 480 * 3));
        assert_eq!(validate_color_frame(&color, 640 * 480 * 3), Ok(()));
    }

    #[test]
    fn wrong_payload_length_is_rejected() {
        let err = validate_depth_frame(&depth_header(), 640 * 480 - 1).unwrap_err();
        assert_eq!(
            err,
            ValidationError::PayloadLength {
                encoding: FrameEncoding::Depth16,
                width: 640,
                height: 480,
                channels: 1,
                expected: 307_200,
                got: 307_199
            }
        );
        assert_eq!(
            err.to_string(),
            "Depth16 frame payload has 307199 elements, expected 307200 (640 × 480 × 1)"
        );
        // A colour frame counts bytes, three per pixel.
        assert!(matches!(
            validate_color_frame(&color_header(), 640 * 480),
            Err(ValidationError::PayloadLength {
                expected: 921_600,
                got: 307_200,
                channels: 3,
                ..
            })
        ));
    }

    #[test]
    fn wrong_encoding_for_the_service_is_rejected() {
        assert_eq!(
            validate_depth_frame(&color_header(), 640 * 480 * 3),
            Err(ValidationError::WrongEncoding {
                expected: FrameEncoding::Depth16,
                got: FrameEncoding::Bgr8
            })
        );
        assert_eq!(
            validate_color_frame(&depth_header(), 640 * 480),
            Err(ValidationError::WrongEncoding {
                expected: FrameEncoding::Bgr8,
                got: FrameEncoding::Depth16
            })
        );
    }

    #[test]
    fn unknown_encoding_is_rejected() {
        let bad = FrameHeader {
            encoding: 9,
            ..depth_header()
        };
        let expected = ValidationError::UnknownDiscriminant {
            field: Field::new("FrameHeader.encoding"),
            value: 9,
            allowed: "0 = Depth16, 1 = Bgr8",
        };
        assert_eq!(bad.validate(), Err(expected));
        assert_eq!(bad.expected_payload_len(), Err(expected));
        assert_eq!(validate_depth_frame(&bad, 640 * 480), Err(expected));
    }

    #[test]
    fn bad_depth_scale_is_rejected() {
        for scale in [0.0, -0.001] {
            let bad = FrameHeader {
                depth_scale_m: scale,
                ..depth_header()
            };
            assert_eq!(
                bad.validate(),
                Err(ValidationError::OutOfRange {
                    field: Field::new("FrameHeader.depth_scale_m"),
                    value: scale,
                    allowed: Range::GreaterThan(0.0)
                })
            );
        }
        let bad = FrameHeader {
            depth_scale_m: f64::INFINITY,
            ..depth_header()
        };
        assert!(matches!(
            bad.validate(),
            Err(ValidationError::NotFinite { field, .. }) if field == Field::new("FrameHeader.depth_scale_m")
        ));
    }

    #[test]
    fn nested_errors_are_reported() {
        let mut bad = depth_header();
        bad.intrinsics.fx = -1.0;
        assert_eq!(
            validate_depth_frame(&bad, 640 * 480)
                .unwrap_err()
                .to_string(),
            "CameraIntrinsics.fx = -1 must be > 0"
        );

        let mut bad = depth_header();
        bad.camera_pose.rotation[0][2] = 1.0; // a reflection
        assert!(matches!(
            bad.validate(),
            Err(ValidationError::NotRightHanded { .. })
        ));

        let mut bad = depth_header();
        bad.header.source_stamp_ns = bad.header.stamp_ns + 1;
        assert!(matches!(
            bad.validate(),
            Err(ValidationError::SourceAfterStamp { .. })
        ));

        let bad = FrameHeader {
            reserved: 1,
            ..depth_header()
        };
        assert_eq!(
            bad.validate(),
            Err(ValidationError::ReservedNotZero {
                field: Field::new("FrameHeader.reserved"),
                value: 1
            })
        );
    }

    #[test]
    fn payload_length_of_an_oversized_image_is_refused() {
        // u32::MAX² × 3 does not fit in a usize: no wrapped length, an error naming the field.
        let mut huge = color_header();
        huge.intrinsics.width = u32::MAX;
        huge.intrinsics.height = u32::MAX;
        assert_eq!(
            huge.expected_payload_len(),
            Err(ValidationError::IntegerOutOfRange {
                field: Field::new("CameraIntrinsics.width"),
                value: u32::MAX.into(),
                min: 1,
                max: MAX_IMAGE_DIMENSION.into()
            })
        );
        huge.intrinsics.width = 640;
        assert!(matches!(
            huge.expected_payload_len(),
            Err(ValidationError::IntegerOutOfRange { field, .. })
                if field == Field::new("CameraIntrinsics.height")
        ));
        huge.intrinsics.height = MAX_IMAGE_DIMENSION;
        assert_eq!(huge.expected_payload_len(), Ok(640 * 8192 * 3));
    }

    #[test]
    fn default_header_is_not_valid() {
        assert!(FrameHeader::default().validate().is_err());
    }
}
