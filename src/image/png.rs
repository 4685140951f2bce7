//! 8-bit sRGB PNG previews of linear HDR images, through the `image` crate.
//!
//! Tone mapping is fixed and documented so previews are comparable: each value is scaled by
//! `2^exposure`, clamped to [0, 1] and encoded with the sRGB transfer function (IEC 61966-2-1).

use crate::error::{Error, Result};
use crate::image::ImageView;
use crate::util::atomic::write_atomic;
use std::path::Path;

/// The sRGB encoding of a linear value in [0, 1].
#[inline]
pub fn srgb_encode(x: f32) -> f32 {
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// Writes `img` (1 or 3 channels) as an 8-bit sRGB PNG, atomically.
pub fn write_png_srgb(path: &Path, img: &ImageView<'_>, exposure: f32) -> Result<()> {
    if img.channels != 3 && img.channels != 1 {
        return Err(Error::Invalid(format!(
            "write_png: image must have 1 or 3 channels, has {}",
            img.channels
        )));
    }
    let scale = exposure.exp2();
    let bytes: Vec<u8> = img
        .data
        .iter()
        .map(|&v| {
            let v = if v.is_finite() {
                (v * scale).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (srgb_encode(v) * 255.0 + 0.5) as u8
        })
        .collect();
    let color = if img.channels == 3 {
        image::ExtendedColorType::Rgb8
    } else {
        image::ExtendedColorType::L8
    };
    write_atomic(path, |w| {
        image::write_buffer_with_format(
            w,
            &bytes,
            img.width as u32,
            img.height as u32,
            color,
            image::ImageFormat::Png,
        )
        .map_err(|e| match e {
            image::ImageError::IoError(source) => Error::Io {
                path: path.to_path_buf(),
                source,
            },
            e => Error::BadFile {
                path: path.to_path_buf(),
                msg: format!("PNG encoding failed: {e}"),
            },
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_endpoints_and_midpoint() {
        assert_eq!(srgb_encode(0.0), 0.0);
        // 1e-6: f32 rounding of the sRGB curve at its endpoint.
        assert!((srgb_encode(1.0) - 1.0).abs() < 1e-6);
        // Linear 0.214 is sRGB ~0.5 (the familiar 128 ↔ 0.216 pair). 2e-3: one 8-bit step/2.
        assert!((srgb_encode(0.214) - 0.5).abs() < 2e-3);
    }
}
