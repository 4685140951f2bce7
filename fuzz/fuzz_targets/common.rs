//! Shared by the fuzz targets (included with `#[path]`, not a crate of its own): writing the
//! input to a file of the parser's extension, and the invariants of what a reader returns.
// Each target uses the half of this file its parser needs.
#![allow(dead_code)]

use spheremap::geometry::mesh::Mesh;
use spheremap::image::Image;
use std::io::Write;
use std::path::PathBuf;

/// `bytes` as this process's input file `spheremap-fuzz-<pid>.<ext>` (tmpfs where there is
/// one), rewritten for each input: the readers take paths, as users call them.
pub fn input_file(bytes: &[u8], ext: &str) -> PathBuf {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let path = dir.join(format!("spheremap-fuzz-{}.{ext}", std::process::id()));
    std::fs::File::create(&path)
        .and_then(|mut f| f.write_all(bytes))
        .expect("the fuzz input file can be written");
    path
}

/// An image a reader returned is consistent: non-empty, its buffer the size its shape says,
/// three channels (the readers' float32 RGB).
pub fn check_image(img: &Image) {
    assert!(img.width > 0 && img.height > 0);
    assert_eq!(img.channels, 3);
    assert_eq!(img.data.len(), img.width * img.height * img.channels);
}

/// A mesh a parser returned is valid: one normal per position, unit normals, every index in
/// range, finite positions (the gate drops the rest).
pub fn check_mesh(m: &Mesh) {
    assert_eq!(m.normals.len(), m.positions.len());
    let n = m.positions.len();
    assert!(m.triangles.iter().flatten().all(|&i| (i as usize) < n));
    for v in &m.normals {
        let len = v.iter().map(|c| f64::from(*c).powi(2)).sum::<f64>().sqrt();
        assert!((len - 1.0).abs() < 1e-5, "normal {v:?}");
    }
    for t in &m.triangles {
        for &i in t {
            assert!(m.positions[i as usize].iter().all(|c| c.is_finite()));
        }
    }
}
