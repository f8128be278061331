//! Fixed-size, NUL-padded UTF-8 text fields.

use crate::error::{Field, ValidationError};

/// Reads a NUL-padded UTF-8 text: the bytes up to the first NUL (or all of them) must be
/// UTF-8 and every byte after that NUL must be 0.
pub(crate) fn read<'a>(path: &'static str, bytes: &'a [u8]) -> Result<&'a str, ValidationError> {
    let len = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    if let Some((offset, &value)) = bytes.iter().enumerate().skip(len).find(|&(_, &b)| b != 0) {
        return Err(ValidationError::PaddingNotZero {
            field: Field::element(path, offset),
            value,
        });
    }
    core::str::from_utf8(&bytes[..len]).map_err(|e| ValidationError::InvalidUtf8 {
        field: Field::new(path),
        valid_up_to: e.valid_up_to(),
    })
}

/// Writes `text` NUL-padded into `bytes`. The caller has checked that it fits and holds no
/// NUL.
pub(crate) fn write(bytes: &mut [u8], text: &str) {
    debug_assert!(text.len() <= bytes.len() && !text.contains('\0'));
    let (head, tail) = bytes.split_at_mut(text.len());
    head.copy_from_slice(text.as_bytes());
    tail.fill(0);
}

/// Checks that `text` fits into `capacity` bytes and holds no NUL.
pub(crate) fn check_fits(
    path: &'static str,
    text: &str,
    capacity: usize,
) -> Result<(), ValidationError> {
    if text.len() > capacity {
        return Err(ValidationError::TooLong {
            field: Field::new(path),
            len: text.len(),
            max: capacity,
        });
    }
    if let Some(offset) = text.bytes().position(|b| b == 0) {
        return Err(ValidationError::ContainsNul {
            field: Field::new(path),
            offset,
        });
    }
    Ok(())
}

/// The longest prefix of `text` that holds no NUL, is at most `max` bytes long and ends on a
/// character boundary.
pub(crate) fn truncate(text: &str, max: usize) -> &str {
    let text = text.split('\0').next().unwrap_or_default();
    if text.len() <= max {
        return text;
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_accepts_nul_padded_and_full_texts() {
        assert_eq!(read("T.f", b"abc\0\0\0"), Ok("abc"));
        assert_eq!(read("T.f", b"abcdef"), Ok("abcdef"));
        assert_eq!(read("T.f", b"\0\0"), Ok(""));
    }

    #[test]
    fn read_rejects_bytes_after_the_nul() {
        assert_eq!(
            read("T.f", b"ab\0c\0"),
            Err(ValidationError::PaddingNotZero {
                field: Field::element("T.f", 3),
                value: b'c'
            })
        );
    }

    #[test]
    fn read_rejects_invalid_utf8() {
        assert_eq!(
            read("T.f", &[b'a', 0xff, 0]),
            Err(ValidationError::InvalidUtf8 {
                field: Field::new("T.f"),
                valid_up_to: 1
            })
        );
    }

    #[test]
    fn write_pads_with_nul() {
        let mut bytes = [0xaa_u8; 5];
        write(&mut bytes, "hi");
        assert_eq!(bytes, *b"hi\0\0\0");
    }

    #[test]
    fn truncate_stops_at_nul_and_char_boundary() {
        assert_eq!(truncate("abc\0def", 10), "abc");
        assert_eq!(truncate("abcdef", 4), "abcd");
        // 'é' is two bytes: cutting at 2 would split it.
        assert_eq!(truncate("aéb", 2), "a");
        assert_eq!(truncate("aéb", 3), "aé");
    }
}
