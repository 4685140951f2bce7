//! Reading image files into float32 RGB [`Image`]s, by file type:
//!
//! - OpenEXR through [`crate::image::exr`] (half/float, layer selection);
//! - Radiance HDR (`.hdr`, RGBE) through the `image` crate: linear radiance as stored;
//! - PNG (and other 8/16-bit formats the `image` crate decodes) through the `image` crate:
//!   8- and 16-bit data are **sRGB-decoded** to linear (IEC 61966-2-1), as Mitsuba does for
//!   uint8 bitmaps; a grey image is replicated to RGB; alpha is dropped.
//!
//! Errors name the file: a missing file is [`Error::NotFound`], a truncated or corrupt one
//! [`Error::BadFile`], an unknown format [`Error::Unsupported`], an image too large for the
//! memory guard [`Error::TooLarge`].

use crate::error::{Error, Result};
use crate::image::exr::read_exr;
use crate::image::Image;
use crate::util::limits::check_image;
use std::path::Path;

/// The linear value of an sRGB-encoded value in [0, 1].
#[inline]
pub fn srgb_decode(x: f32) -> f32 {
    if x <= 0.040_45 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

/// Reads `path` as float32 RGB; `layer` selects an EXR layer and is an error elsewhere.
pub fn read_image(path: &Path, layer: Option<&str>) -> Result<Image> {
    if !path.exists() {
        return Err(Error::NotFound(path.to_path_buf()));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if ext.as_deref() == Some("exr") {
        return read_exr(path, layer);
    }
    if let Some(l) = layer {
        return Err(Error::Invalid(format!(
            "{}: layer {l:?} given, but only EXR files have layers",
            path.display()
        )));
    }
    read_with_image_crate(path)
}

fn read_with_image_crate(path: &Path) -> Result<Image> {
    use image::{DynamicImage, ImageDecoder, ImageError, ImageReader};
    let bad = |msg: String| Error::BadFile {
        path: path.to_path_buf(),
        msg,
    };
    let decode_error = |e: ImageError| match e {
        ImageError::Unsupported(u) => Error::Unsupported {
            path: path.to_path_buf(),
            msg: u.to_string(),
        },
        ImageError::Limits(l) => Error::TooLarge(format!("{}: {l}", path.display())),
        other => bad(format!("corrupt or truncated image ({other})")),
    };
    let reader = ImageReader::open(path)
        .map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if reader.format().is_none() {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            msg: "unknown image format (EXR, HDR and PNG are read here; \
                  the Python side reads others with OpenImageIO)"
                .into(),
        });
    }
    // The header first: the memory guard sees the size before any pixel is decoded.
    let decoder = reader
        .into_decoder()
        .map_err(|e| bad(format!("cannot read the image header ({e})")))?;
    let (w, h) = decoder.dimensions();
    check_image(&path.display().to_string(), w as usize, h as usize, 3)?;
    let img = DynamicImage::from_decoder(decoder).map_err(decode_error)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = match img {
        DynamicImage::ImageRgb32F(b) => b.into_raw(),
        DynamicImage::ImageRgba32F(b) => b
            .into_raw()
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        other => {
            // 8- and 16-bit data, grey or colour, widened to 16-bit RGB, decoded by a table.
            let lut: Vec<f32> = (0..=u16::MAX)
                .map(|v| srgb_decode(f32::from(v) / 65535.0))
                .collect();
            other
                .to_rgb16()
                .into_raw()
                .into_iter()
                .map(|v| lut[v as usize])
                .collect()
        }
    };
    Ok(Image {
        width: w,
        height: h,
        channels: 3,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("spheremap-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn png_is_srgb_decoded_and_grey_replicated() {
        let p = tmp("g.png");
        image::GrayImage::from_raw(2, 1, vec![128, 255])
            .unwrap()
            .save(&p)
            .unwrap();
        let img = read_image(&p, None).unwrap();
        assert_eq!((img.width, img.height, img.channels), (2, 1, 3));
        // 1e-3: the familiar sRGB pair 128 ↔ 0.2158, up to 8-bit/16-bit scaling.
        assert!((img.data[0] - 0.2158).abs() < 1e-3 && img.data[0] == img.data[2]);
        // 1e-6: the sRGB curve's endpoint in f32.
        assert!((img.data[3] - 1.0).abs() < 1e-6);
        assert!(read_image(&p, Some("specular")).is_err());
    }

    #[test]
    fn hdr_round_trips_within_rgbe_precision() {
        let p = tmp("x.hdr");
        let px = [
            image::Rgb([0.25_f32, 3.0, 1000.0]),
            image::Rgb([0.0, 1e-3, 7.5]),
        ];
        let f = std::fs::File::create(&p).unwrap();
        image::codecs::hdr::HdrEncoder::new(f)
            .encode(&px, 2, 1)
            .unwrap();
        let img = read_image(&p, None).unwrap();
        for (a, b) in img.data.iter().zip(px.iter().flat_map(|q| q.0)) {
            // 1/128 of the pixel's largest channel: RGBE keeps 8 mantissa bits per channel
            // under a shared exponent.
            let big = px
                .iter()
                .map(|q| q.0.iter().copied().fold(0.0, f32::max))
                .fold(0.0, f32::max);
            assert!((a - b).abs() <= big / 128.0, "{a} vs {b}");
        }
    }

    #[test]
    fn truncated_unknown_and_missing_files_are_named_errors() {
        let p = tmp("t.png");
        image::RgbImage::new(16, 16).save(&p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let t = tmp("trunc.png");
        std::fs::write(&t, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_image(&t, None).unwrap_err();
        assert!(matches!(e, Error::BadFile { .. }), "{e}");
        assert!(e.to_string().contains("trunc.png"));
        let u = tmp("u.xyz");
        std::fs::write(&u, b"not an image at all").unwrap();
        assert!(matches!(
            read_image(&u, None),
            Err(Error::Unsupported { .. })
        ));
        assert!(matches!(
            read_image(&tmp("none.png"), None),
            Err(Error::NotFound(_))
        ));
    }
}
