//! PLY meshes (the formats as [`super::files`] documents them): parsed into the gate
//! [`Mesh::new`], and written as binary little-endian PLY, atomically.

use super::files::{bad, unsupported};
use super::{Mesh, MeshReport};
use crate::error::{Error, Result};
use crate::util::atomic::write_atomic;
use std::io::Write;
use std::path::Path;

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Ty {
    fn from_name(s: &str) -> Option<Ty> {
        Some(match s {
            "char" | "int8" => Ty::I8,
            "uchar" | "uint8" => Ty::U8,
            "short" | "int16" => Ty::I16,
            "ushort" | "uint16" => Ty::U16,
            "int" | "int32" => Ty::I32,
            "uint" | "uint32" => Ty::U32,
            "float" | "float32" => Ty::F32,
            "double" | "float64" => Ty::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::F64 => 8,
        }
    }
    fn is_int(self) -> bool {
        !matches!(self, Ty::F32 | Ty::F64)
    }
}

#[derive(Debug)]
struct Prop {
    name: String,
    /// `Some(count type)` for a list property.
    list: Option<Ty>,
    ty: Ty,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Little,
    Big,
}

/// The body reader: whitespace tokens (ascii) or a byte cursor (binary).
enum Body<'a> {
    Ascii(std::str::SplitAsciiWhitespace<'a>),
    Binary {
        data: &'a [u8],
        pos: usize,
        big: bool,
    },
}

impl Body<'_> {
    /// The next value of type `ty` as f64 (exact for every PLY type), or `None` when the
    /// data ends or (ascii) the token is not a number of that type.
    fn read(&mut self, ty: Ty) -> Option<f64> {
        match self {
            Body::Ascii(it) => {
                let t = it.next()?;
                if ty.is_int() {
                    t.parse::<i64>().ok().map(|v| v as f64)
                } else {
                    t.parse::<f64>().ok()
                }
            }
            Body::Binary { data, pos, big } => {
                let n = ty.size();
                let b = data.get(*pos..*pos + n)?;
                *pos += n;
                let mut a = [0_u8; 8];
                a[..n].copy_from_slice(b);
                if *big {
                    a[..n].reverse();
                }
                Some(match ty {
                    Ty::I8 => f64::from(a[0] as i8),
                    Ty::U8 => f64::from(a[0]),
                    Ty::I16 => f64::from(i16::from_le_bytes([a[0], a[1]])),
                    Ty::U16 => f64::from(u16::from_le_bytes([a[0], a[1]])),
                    Ty::I32 => f64::from(i32::from_le_bytes([a[0], a[1], a[2], a[3]])),
                    Ty::U32 => f64::from(u32::from_le_bytes([a[0], a[1], a[2], a[3]])),
                    Ty::F32 => f64::from(f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
                    Ty::F64 => f64::from_le_bytes(a),
                })
            }
        }
    }
}

fn parse_header(text: &str, path: &Path) -> Result<(Format, Vec<Element>)> {
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(bad(path, "not a PLY file (first line is not 'ply')"));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (k, line) in lines.enumerate() {
        let ln = k + 2;
        let toks: Vec<&str> = line.split_whitespace().collect();
        let herr = |msg: &str| bad(path, format!("header line {ln}: {msg}: {line:?}"));
        match toks.as_slice() {
            [] | ["comment" | "obj_info", ..] => {}
            ["format", f, _ver] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Little,
                    "binary_big_endian" => Format::Big,
                    other => return Err(unsupported(path, format!("PLY format {other:?}"))),
                });
            }
            ["element", name, count] => elements.push(Element {
                name: (*name).to_string(),
                count: count
                    .parse()
                    .map_err(|_| herr("element count is not a non-negative integer"))?,
                props: Vec::new(),
            }),
            ["property", rest @ ..] => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| herr("property before any element"))?;
                let prop = match rest {
                    ["list", ct, it, name] => Prop {
                        name: (*name).to_string(),
                        list: Some(Ty::from_name(ct).ok_or_else(|| herr("unknown type"))?),
                        ty: Ty::from_name(it).ok_or_else(|| herr("unknown type"))?,
                    },
                    [ty, name] => Prop {
                        name: (*name).to_string(),
                        list: None,
                        ty: Ty::from_name(ty).ok_or_else(|| herr("unknown type"))?,
                    },
                    _ => return Err(herr("malformed property")),
                };
                if prop.list.is_some_and(|t| !t.is_int()) {
                    return Err(herr("a list count must have an integer type"));
                }
                el.props.push(prop);
            }
            ["end_header"] => break,
            _ => return Err(herr("unrecognised header statement")),
        }
    }
    let format = format.ok_or_else(|| bad(path, "header has no 'format' line"))?;
    Ok((format, elements))
}

/// Reads one record of `el`: scalars into `scalars` (by property), the face index list (the
/// property `idx_prop`) into `corners`, checked against `nverts`; an error names the property.
fn read_record(
    body: &mut Body<'_>,
    el: &Element,
    idx_prop: usize,
    nverts: usize,
    scalars: &mut [f64],
    corners: &mut Vec<u32>,
) -> std::result::Result<(), String> {
    for (k, p) in el.props.iter().enumerate() {
        match p.list {
            None => {
                scalars[k] = body.read(p.ty).ok_or_else(|| {
                    format!(
                        "property '{}' missing or malformed (truncated file?)",
                        p.name
                    )
                })?;
            }
            Some(ct) => {
                let n = body.read(ct).ok_or_else(|| {
                    format!(
                        "list '{}' count missing or malformed (truncated file?)",
                        p.name
                    )
                })?;
                if !(n >= 0.0) {
                    return Err(format!("list '{}' has a negative count", p.name));
                }
                if k == idx_prop {
                    corners.clear();
                }
                for _ in 0..n as usize {
                    let v = body.read(p.ty).ok_or_else(|| {
                        format!(
                            "list '{}' entry missing or malformed (truncated file?)",
                            p.name
                        )
                    })?;
                    if k == idx_prop {
                        if !(v >= 0.0) || v as usize >= nverts {
                            return Err(format!(
                                "vertex index {v} out of range ({nverts} vertices)"
                            ));
                        }
                        corners.push(v as u32);
                    }
                }
            }
        }
    }
    Ok(())
}

/// The header's format and elements, and the byte offset where the body starts.
fn split_header(bytes: &[u8], path: &Path) -> Result<(Format, Vec<Element>, usize)> {
    const END: &[u8] = b"end_header";
    let end = bytes
        .windows(END.len())
        .position(|w| w == END)
        .ok_or_else(|| bad(path, "no 'end_header' line"))?;
    let mut body_start = end + END.len();
    // The header ends with "\n" (or "\r\n"); the body starts right after.
    while body_start < bytes.len() && bytes[body_start] != b'\n' {
        body_start += 1;
    }
    body_start = (body_start + 1).min(bytes.len());
    let header = std::str::from_utf8(&bytes[..end + END.len()])
        .map_err(|_| bad(path, "header is not ASCII text"))?;
    let (format, elements) = parse_header(header, path)?;
    Ok((format, elements, body_start))
}

/// Parses PLY bytes (see the module docs); `path` only names the file in errors.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<(Mesh, MeshReport)> {
    let (format, elements, body_start) = split_header(bytes, path)?;
    let mut body = match format {
        Format::Ascii => Body::Ascii(
            std::str::from_utf8(&bytes[body_start..])
                .map_err(|_| bad(path, "ascii body is not text"))?
                .split_ascii_whitespace(),
        ),
        Format::Little | Format::Big => Body::Binary {
            data: &bytes[body_start..],
            pos: 0,
            big: format == Format::Big,
        },
    };
    let mut positions: Vec<[f32; 3]> = Vec::new();
    let mut normals: Vec<[f32; 3]> = Vec::new();
    let mut has_normals = false;
    let mut tris: Vec<[u32; 3]> = Vec::new();
    let mut seen_vertex = false;
    for el in &elements {
        let find = |n: &str| {
            el.props
                .iter()
                .position(|p| p.name == n && p.list.is_none())
        };
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        let (xyz, nxyz) = if is_vertex {
            seen_vertex = true;
            let xyz = [find("x"), find("y"), find("z")];
            if xyz.iter().any(Option::is_none) {
                return Err(bad(path, "element 'vertex' lacks an x, y or z property"));
            }
            let n = [find("nx"), find("ny"), find("nz")];
            has_normals = n.iter().all(Option::is_some);
            positions.reserve(el.count.min(1 << 24));
            (xyz.map(Option::unwrap), n.map(|i| i.unwrap_or(usize::MAX)))
        } else {
            ([usize::MAX; 3], [usize::MAX; 3])
        };
        let idx_prop = if is_face {
            let k = el
                .props
                .iter()
                .position(|p| {
                    p.list.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index")
                })
                .ok_or_else(|| {
                    bad(
                        path,
                        "element 'face' lacks a vertex_indices (or vertex_index) list",
                    )
                })?;
            if !el.props[k].ty.is_int() {
                return Err(bad(path, "face vertex indices must have an integer type"));
            }
            k
        } else {
            usize::MAX
        };
        if el.props.is_empty() {
            // Records without properties hold nothing: reading `count` of them (up to 2⁶⁴,
            // from the header alone) would only spin (found by the fuzzer, read_ply).
            continue;
        }
        let mut scalars = vec![0.0_f64; el.props.len()];
        let mut corners: Vec<u32> = Vec::new();
        for i in 0..el.count {
            let at = |msg: &str| bad(path, format!("element '{}' {i}: {msg}", el.name));
            read_record(
                &mut body,
                el,
                idx_prop,
                positions.len(),
                &mut scalars,
                &mut corners,
            )
            .map_err(|m| at(&m))?;
            if is_vertex {
                positions.push(xyz.map(|k| scalars[k] as f32));
                if has_normals {
                    normals.push(nxyz.map(|k| scalars[k] as f32));
                }
            } else if is_face {
                if corners.len() < 3 {
                    return Err(at(&format!(
                        "face has {} corners (3 needed)",
                        corners.len()
                    )));
                }
                for k in 1..corners.len() - 1 {
                    tris.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
        }
        if is_face && !seen_vertex {
            return Err(bad(path, "element 'face' comes before element 'vertex'"));
        }
    }
    if tris.is_empty() {
        return Err(bad(path, "no faces (element 'face' missing or empty)"));
    }
    Mesh::new(positions, has_normals.then_some(normals), tris).map_err(|e| bad(path, e.to_string()))
}

/// The bytes of a binary little-endian PLY of `mesh`: float x y z nx ny nz per vertex,
/// `uchar`-counted `uint` vertex_indices per face.
pub fn ply_bytes(mesh: &Mesh) -> Vec<u8> {
    let mut out = Vec::with_capacity(64 + mesh.positions.len() * 24 + mesh.triangles.len() * 13);
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by spheremap\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\n\
         element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
        mesh.positions.len(),
        mesh.triangles.len()
    );
    out.extend_from_slice(header.as_bytes());
    for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
        for c in p.iter().chain(n) {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for i in t {
            out.extend_from_slice(&i.to_le_bytes());
        }
    }
    out
}

/// Writes `mesh` as a binary little-endian PLY ([`ply_bytes`]), atomically: the file
/// appears complete under its name or not at all ([`write_atomic`]).
pub fn write_ply(path: &Path, mesh: &Mesh) -> Result<()> {
    let bytes = ply_bytes(mesh);
    write_atomic(path, |w| {
        w.write_all(&bytes).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fmt::Write as _;

    /// A tetrahedron-ish test mesh written by hand in each PLY format, with an extra element
    /// and extra properties (uchar colour, a list of doubles) that must be skipped.
    fn ply_file(format: &str, normals: bool) -> Vec<u8> {
        let verts: [[f64; 3]; 4] = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let faces: [&[i32]; 2] = [&[0, 2, 1], &[0, 1, 3, 2]];
        let mut h = format!("ply\nformat {format} 1.0\ncomment test\nelement junk 2\nproperty short a\nproperty list uchar double b\nelement vertex 4\nproperty double x\nproperty float y\nproperty uchar red\nproperty float z\n");
        if normals {
            h += "property float nx\nproperty float ny\nproperty double nz\n";
        }
        h += "element face 2\nproperty uchar flags\nproperty list int uint vertex_indices\nend_header\n";
        let mut out = h.into_bytes();
        if format == "ascii" {
            let mut s = String::from("7 2 1.5 2.5\n-3 0\n");
            for v in verts {
                write!(s, "{} {} 200 {}", v[0], v[1], v[2]).unwrap();
                if normals {
                    s += " 0 0 1";
                }
                s += "\n";
            }
            for f in faces {
                write!(s, "1 {}", f.len()).unwrap();
                for i in f {
                    write!(s, " {i}").unwrap();
                }
                s += "\n";
            }
            out.extend_from_slice(s.as_bytes());
            return out;
        }
        let big = format == "binary_big_endian";
        macro_rules! put {
            ($v:expr) => {{
                let v = $v;
                out.extend_from_slice(&if big {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                });
            }};
        }
        put!(7_i16);
        put!(2_u8);
        put!(1.5_f64);
        put!(2.5_f64);
        put!(-3_i16);
        put!(0_u8);
        for v in verts {
            put!(v[0]);
            put!(v[1] as f32);
            put!(200_u8);
            put!(v[2] as f32);
            if normals {
                put!(0.0_f32);
                put!(0.0_f32);
                put!(1.0_f64);
            }
        }
        for f in faces {
            put!(1_u8);
            put!(f.len() as i32);
            for &i in f {
                put!(i as u32);
            }
        }
        out
    }

    #[test]
    fn ply_all_three_formats_read_the_same_mesh() {
        let mut meshes = Vec::new();
        for fmt in ["ascii", "binary_little_endian", "binary_big_endian"] {
            for normals in [true, false] {
                let (m, r) = parse_ply(&ply_file(fmt, normals), Path::new("t.ply"))
                    .unwrap_or_else(|e| panic!("{fmt}: {e}"));
                assert_eq!(r.normals_computed, !normals, "{fmt}");
                assert_eq!(m.triangles, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2]], "{fmt}");
                assert_eq!(m.positions[3], [0.0, 0.0, 1.0], "{fmt}");
                if normals {
                    assert!(m.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]));
                }
                meshes.push((normals, m));
            }
        }
        for (n, m) in &meshes {
            let first = &meshes[usize::from(!*n)].1;
            assert_eq!(m, first);
        }
    }

    #[test]
    fn ply_vertex_index_name_and_uint_counts_are_accepted() {
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                    property float z\nelement face 1\nproperty list uint int vertex_index\n\
                    end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        let (m, _) = parse_ply(text.as_bytes(), Path::new("t.ply")).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn ply_nan_vertex_and_degenerate_face_are_skipped_and_counted() {
        let text = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                    property float z\nelement face 3\nproperty list uchar int vertex_indices\n\
                    end_header\n0 0 0\n1 0 0\n0 1 0\nnan 0 0\n3 0 1 2\n3 0 1 3\n3 0 0 1\n";
        let (m, r) = parse_ply(text.as_bytes(), Path::new("t.ply")).unwrap();
        assert_eq!(m.triangles.len(), 1);
        assert_eq!((r.skipped_degenerate, r.skipped_non_finite), (1, 1));
    }

    #[test]
    fn ply_malformed_content_names_the_element() {
        let path = Path::new("t.ply");
        let good = ply_file("binary_little_endian", true);
        // Truncated in the face element.
        match parse_ply(&good[..good.len() - 3], path) {
            Err(Error::BadFile { msg, .. }) => assert!(msg.contains("element 'face' 1"), "{msg}"),
            other => panic!("{other:?}"),
        }
        let bad_index = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n\
                         property float y\nproperty float z\nelement face 1\n\
                         property list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n";
        match parse_ply(bad_index.as_bytes(), path) {
            Err(Error::BadFile { msg, .. }) => {
                assert!(
                    msg.contains("element 'face' 0") && msg.contains('7'),
                    "{msg}"
                );
            }
            other => panic!("{other:?}"),
        }
        let bad_number = bad_index.replace("1 0 0\n0 1", "1 zz 0\n0 1");
        match parse_ply(bad_number.as_bytes(), path) {
            Err(Error::BadFile { msg, .. }) => assert!(msg.contains("element 'vertex' 1"), "{msg}"),
            other => panic!("{other:?}"),
        }
        let fmt = bad_index.replace("ascii", "binary_middle_endian");
        assert!(matches!(
            parse_ply(fmt.as_bytes(), path),
            Err(Error::Unsupported { .. })
        ));
        assert!(matches!(
            parse_ply(b"plx\n", path),
            Err(Error::BadFile { .. })
        ));
    }

    #[test]
    fn an_element_without_properties_of_any_count_is_read_at_once() {
        // The fuzzer's input (read_ply, a timeout): 3.3e18 empty records of an unknown
        // element. Records without properties hold no bytes: skipped, not spun through.
        let text = "ply\nformat ascii 1.0\nelement veertex 3333333333333333333\nend_header0\n";
        let t0 = std::time::Instant::now();
        match parse_ply(text.as_bytes(), Path::new("t.ply")) {
            Err(Error::BadFile { msg, .. }) => assert!(msg.contains("no faces"), "{msg}"),
            other => panic!("{other:?}"),
        }
        // 1 s: the parse is a header read (microseconds); the loop it replaced ran for hours.
        assert!(t0.elapsed().as_secs_f64() < 1.0);
        // And empty records beside real ones change nothing.
        let mixed = "ply\nformat ascii 1.0\nelement marker 1000000000\nelement vertex 3\n\
                     property float x\nproperty float y\nproperty float z\nelement face 1\n\
                     property list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        let (m, _) = parse_ply(mixed.as_bytes(), Path::new("t.ply")).unwrap();
        assert_eq!(m.triangles.len(), 1);
    }
}
