//! The memory guard: every allocation whose size comes from a caller is checked here
//! first, so an absurd size is a clear [`Error::TooLarge`] instead of an abort.

use crate::error::{Error, Result};

/// The largest image side the core accepts (a 16k sphere map is already 3 GiB of RGB f32).
pub const MAX_SIDE: usize = 16_384;
/// The most bytes one output buffer may take (4 GiB; this machine kind has 24 GiB).
pub const MAX_BYTES: usize = 4 << 30;
/// The most stratified samples per texel or pixel side (k×k samples; 64² = 4096).
pub const MAX_SAMPLES: usize = 64;

/// Checks a `width`×`height`×`channels` f32 buffer against the guard.
pub fn check_image(what: &str, width: usize, height: usize, channels: usize) -> Result<()> {
    if width == 0 || height == 0 || channels == 0 {
        return Err(Error::Invalid(format!(
            "{what}: size {width}x{height}x{channels} is empty"
        )));
    }
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(Error::TooLarge(format!(
            "{what}: size {width}x{height} exceeds the limit of {MAX_SIDE} per side"
        )));
    }
    let bytes = width * height * channels * 4;
    if bytes > MAX_BYTES {
        return Err(Error::TooLarge(format!(
            "{what}: {width}x{height}x{channels} float32 needs {} MiB, over the {} MiB guard",
            bytes >> 20,
            MAX_BYTES >> 20
        )));
    }
    Ok(())
}

/// Checks a per-side stratified sample count.
pub fn check_samples(what: &str, samples: usize) -> Result<()> {
    if samples == 0 || samples > MAX_SAMPLES {
        return Err(Error::Invalid(format!(
            "{what}: samples per side must be in 1..={MAX_SAMPLES}, got {samples}"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guard_accepts_ordinary_and_refuses_absurd_sizes() {
        assert!(check_image("map", 1024, 1024, 3).is_ok());
        assert!(matches!(
            check_image("map", 0, 4, 3),
            Err(Error::Invalid(_))
        ));
        assert!(matches!(
            check_image("map", 1 << 20, 4, 3),
            Err(Error::TooLarge(_))
        ));
        assert!(matches!(
            check_image("map", 16_384, 16_384, 5),
            Err(Error::TooLarge(_))
        ));
        assert!(check_samples("s", 0).is_err());
        assert!(check_samples("s", 65).is_err());
        assert!(check_samples("s", 4).is_ok());
    }
}
