//! Mesh files: OBJ ([`super::obj`]) and PLY ([`super::ply`]) readers and a binary PLY
//! writer. Every reader hands its arrays to [`Mesh::new`], the one validation gate, and
//! returns its [`MeshReport`].
//!
//! - OBJ: `v x y z [w]`, `vn x y z`, `f` with corners `v`, `v/vt`, `v//vn` or `v/vt/vn`;
//!   indices are 1-based, negative ones count back from the latest element (`-1` is the
//!   last `v` so far); polygons are fan-triangulated from their first corner. A position
//!   used with different normals becomes one vertex per (position, normal) pair. If any
//!   corner of any face has no normal the file's normals are all ignored and computed by the
//!   gate (reported as `normals_computed`). Other statements (`vt`, `o`, `g`, `usemtl`, `s`,
//!   `l`, …) are ignored.
//! - PLY: `ascii`, `binary_little_endian`, `binary_big_endian`. `vertex` needs `x y z`, may
//!   have `nx ny nz` (all three, any numeric type); `face` needs a `vertex_indices` (or
//!   `vertex_index`) list of any integer count and index types. Other elements and
//!   properties are read past and ignored. Faces are fan-triangulated.
//!
//! Errors: a missing file is [`Error::NotFound`]; an extension other than `.obj`/`.ply` or a
//! PLY format other than the three is [`Error::Unsupported`]; malformed content is
//! [`Error::BadFile`] naming the line (OBJ) or the element and its index (PLY).

use super::obj::parse_obj;
use super::ply::parse_ply;
use super::{Mesh, MeshReport};
use crate::error::{Error, Result};
use std::path::Path;

pub(super) fn bad(path: &Path, msg: impl Into<String>) -> Error {
    Error::BadFile {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

pub(super) fn unsupported(path: &Path, msg: impl Into<String>) -> Error {
    Error::Unsupported {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            Error::NotFound(path.to_path_buf())
        } else {
            Error::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    })
}

/// Reads an `.obj` or `.ply` file (by extension, case-insensitive) through [`Mesh::new`].
pub fn read_mesh(path: &Path) -> Result<(Mesh, MeshReport)> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("obj") => {
            let bytes = read_bytes(path)?;
            let text = std::str::from_utf8(&bytes)
                .map_err(|e| bad(path, format!("not UTF-8 text ({e})")))?;
            parse_obj(text, path)
        }
        Some("ply") => parse_ply(&read_bytes(path)?, path),
        Some(other) => Err(unsupported(
            path,
            format!("unknown mesh format '.{other}' (use .obj or .ply)"),
        )),
        None => Err(unsupported(
            path,
            "no file extension: cannot tell the mesh format (use .obj or .ply)",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::ply::write_ply;

    fn tmpdir(name: &str) -> std::path::PathBuf {
        let d =
            std::env::temp_dir().join(format!("spheremap-mesh-io-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    const SQUARE_V: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n";

    #[test]
    fn files_missing_unknown_and_round_trip() {
        let d = tmpdir("files");
        let missing = d.join("nope.obj");
        match read_mesh(&missing) {
            Err(Error::NotFound(p)) => assert_eq!(p, missing),
            other => panic!("{other:?}"),
        }
        let stl = d.join("a.stl");
        std::fs::write(&stl, b"solid").unwrap();
        match read_mesh(&stl) {
            Err(e @ Error::Unsupported { .. }) => assert!(e.to_string().contains("a.stl")),
            other => panic!("{other:?}"),
        }
        let obj = d.join("sq.OBJ");
        std::fs::write(&obj, format!("{SQUARE_V}f 1 2 3 4\n")).unwrap();
        let (m, _) = read_mesh(&obj).unwrap();
        let ply = d.join("sq.ply");
        write_ply(&ply, &m).unwrap();
        let (back, r) = read_mesh(&ply).unwrap();
        assert_eq!(back, m);
        assert!(!r.normals_computed);
        let leftovers: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .filter_map(std::result::Result::ok)
            .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
