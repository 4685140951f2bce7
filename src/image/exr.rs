//! OpenEXR files through the `exr` crate: read an RGB layer as float32, write atomically.
//!
//! Channels: a file's channels are named `R`, `G`, `B` (single layer) or `layer.R`, ... (a
//! multi-layer file such as Blender's matcaps, `diffuse.*` and `specular.*`). `layer = None`
//! reads `R, G, B`; `layer = Some("specular")` reads `specular.R, specular.G, specular.B`.
//! Alpha is ignored. Half and float samples are both read as f32. Rows come top first.
//!
//! DWAA/DWAB-compressed files are refused as [`Error::Unsupported`] (the Python side then
//! reads them with OpenImageIO, i.e. the reference OpenEXR decoder): the `exr` crate decodes
//! DWA lossy data slightly differently from OpenEXR (measured on the shared courtyard.exr:
//! 0.027% of values differ, by up to 0.46% relative), and a harness that measures small
//! errors must not add its own.

use crate::error::{Error, Result};
use crate::image::{Image, ImageView};
use crate::util::atomic::write_atomic;
use std::path::Path;

fn bad(path: &Path, msg: impl Into<String>) -> Error {
    Error::BadFile {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

fn map_exr_error(path: &Path, e: exr::error::Error) -> Error {
    use exr::error::Error as E;
    match e {
        E::NotSupported(m) => Error::Unsupported {
            path: path.to_path_buf(),
            msg: format!("EXR feature not supported by the Rust reader: {m}"),
        },
        E::Invalid(m) => bad(path, format!("not a valid EXR file ({m})")),
        E::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            bad(path, "truncated EXR file (unexpected end of data)")
        }
        E::Io(io) => Error::Io {
            path: path.to_path_buf(),
            source: io,
        },
        E::Aborted => bad(path, "reading was aborted"),
    }
}

/// Reads the RGB channels of `layer` (or the unnamed layer) as a float32 image.
pub fn read_exr(path: &Path, layer: Option<&str>) -> Result<Image> {
    use exr::prelude::{read, FlatSamples, ReadChannels, ReadLayers, Text};
    if !path.exists() {
        return Err(Error::NotFound(path.to_path_buf()));
    }
    let meta =
        exr::meta::MetaData::read_from_file(path, false).map_err(|e| map_exr_error(path, e))?;
    if let Some(h) = meta.headers.iter().find(|h| {
        matches!(
            h.compression,
            exr::compression::Compression::DWAA(_) | exr::compression::Compression::DWAB(_)
        )
    }) {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            msg: format!(
                "{} is not read here (the Rust decoder is not bit-exact with OpenEXR for DWA): read it with OpenImageIO",
                h.compression
            ),
        });
    }
    // The memory guard before any pixel is decoded: every channel of every layer is read.
    let mut total = 0_usize;
    for h in &meta.headers {
        let (w, hh, c) = (
            h.layer_size.width(),
            h.layer_size.height(),
            h.channels.list.len(),
        );
        crate::util::limits::check_image(&path.display().to_string(), w, hh, c.max(1))?;
        total = total.saturating_add(w.saturating_mul(hh).saturating_mul(c).saturating_mul(4));
    }
    if total > crate::util::limits::MAX_BYTES {
        return Err(Error::TooLarge(format!(
            "{}: its layers need {} MiB as float32, over the {} MiB guard",
            path.display(),
            total >> 20,
            crate::util::limits::MAX_BYTES >> 20
        )));
    }
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_file(path)
        .map_err(|e| map_exr_error(path, e))?;
    let mut available = Vec::new();
    let want: Vec<String> = ["R", "G", "B"]
        .iter()
        .map(|c| layer.map_or_else(|| (*c).to_string(), |l| format!("{l}.{c}")))
        .collect();
    for part in &img.layer_data {
        let prefix = part.attributes.layer_name.as_ref().map(|t| format!("{t}."));
        let full = |name: &Text| format!("{}{name}", prefix.clone().unwrap_or_default());
        let names: Vec<String> = part
            .channel_data
            .list
            .iter()
            .map(|c| full(&c.name))
            .collect();
        available.extend(names.iter().cloned());
        let idx: Vec<Option<usize>> = want
            .iter()
            .map(|w| names.iter().position(|n| n == w))
            .collect();
        if idx.iter().all(Option::is_some) {
            let (w, h) = (part.size.width(), part.size.height());
            crate::util::limits::check_image(&path.display().to_string(), w, h, 3)?;
            let mut out = Image::zeros(w, h, 3)?;
            for (c, k) in idx.iter().enumerate() {
                let samples = &part.channel_data.list[k.unwrap()].sample_data;
                let vals: Vec<f32> = match samples {
                    FlatSamples::F16(v) => v.iter().map(|x| x.to_f32()).collect(),
                    FlatSamples::F32(v) => v.clone(),
                    FlatSamples::U32(v) => v.iter().map(|&x| x as f32).collect(),
                };
                if vals.len() != w * h {
                    return Err(bad(
                        path,
                        "channel sample count does not match the image size",
                    ));
                }
                for (p, v) in vals.into_iter().enumerate() {
                    out.data[p * 3 + c] = v;
                }
            }
            return Ok(out);
        }
    }
    Err(bad(
        path,
        format!(
            "no channels {} (the file has: {})",
            want.join(", "),
            available.join(", ")
        ),
    ))
}

/// Writes a 3-channel float32 image as an RGB float EXR (ZIP compressed), atomically
/// ([`write_atomic`]): the file appears complete under its name or not at all.
pub fn write_exr(path: &Path, img: &ImageView<'_>) -> Result<()> {
    use exr::prelude::{Encoding, Layer, LayerAttributes, SpecificChannels, Vec2, WritableImage};
    if img.channels != 3 {
        return Err(Error::Invalid(format!(
            "write_exr: image must have 3 channels, has {}",
            img.channels
        )));
    }
    let channels = SpecificChannels::rgb(|p: Vec2<usize>| {
        let px = img.pixel(p.x(), p.y());
        (px[0], px[1], px[2])
    });
    let layer = Layer::new(
        (img.width, img.height),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        channels,
    );
    let image = exr::image::Image::from_layer(layer);
    write_atomic(path, |w| {
        image
            .write()
            .to_buffered(w)
            .map_err(|e| map_exr_error(path, e))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_then_read_round_trips_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("spheremap-exr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ramp.exr");
        let data: Vec<f32> = (0..5 * 3 * 3).map(|v| v as f32 * 0.5 - 3.0).collect();
        let img = ImageView::new(5, 3, 3, &data).unwrap();
        write_exr(&path, &img).unwrap();
        let back = read_exr(&path, None).unwrap();
        assert_eq!((back.width, back.height), (5, 3));
        assert_eq!(back.data, data);
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1);
        assert!(matches!(
            read_exr(&path, Some("specular")),
            Err(Error::BadFile { .. })
        ));
        std::fs::write(dir.join("trunc.exr"), &std::fs::read(&path).unwrap()[..40]).unwrap();
        assert!(matches!(
            read_exr(&dir.join("trunc.exr"), None),
            Err(Error::BadFile { .. })
        ));
        assert!(matches!(
            read_exr(&dir.join("none.exr"), None),
            Err(Error::NotFound(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn oversized_header_is_refused_before_decoding() {
        // A 4×1 file whose header is patched to claim 100000×1 pixels: decoding would fail on
        // the missing data (BadFile); the guard must refuse it from the header (TooLarge).
        let dir = std::env::temp_dir().join(format!("spheremap-exr-big-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("claims-huge.exr");
        let data = vec![0.5_f32; 4 * 3];
        write_exr(&path, &ImageView::new(4, 1, 3, &data).unwrap()).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        let key = b"dataWindow\0box2i\0";
        let at = bytes.windows(key.len()).position(|w| w == key).unwrap() + key.len();
        // After the name and type: the i32 size (16), then xMin, yMin, xMax, yMax.
        bytes[at + 12..at + 16].copy_from_slice(&99_999_i32.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let e = read_exr(&path, None).unwrap_err();
        assert!(matches!(e, Error::TooLarge(_)), "{e}");
        assert!(e.to_string().contains("claims-huge.exr"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
