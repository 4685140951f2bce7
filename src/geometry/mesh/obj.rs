//! OBJ meshes (the format as [`super::files`] documents it): parsed into the gate
//! [`Mesh::new`].

use super::files::bad;
use super::{Mesh, MeshReport};
use crate::error::Result;
use std::collections::HashMap;
use std::path::Path;

/// A 1-based (or negative, relative) OBJ index resolved against `count` elements so far.
fn obj_index(tok: &str, count: usize, what: &str) -> std::result::Result<usize, String> {
    let i: i64 = tok
        .parse()
        .map_err(|_| format!("{what} index {tok:?} is not an integer"))?;
    let n = count as i64;
    let k = if i > 0 { i - 1 } else { n + i };
    if i == 0 || k < 0 || k >= n {
        return Err(format!(
            "{what} index {i} is out of range ({count} defined so far)"
        ));
    }
    Ok(k as usize)
}

fn floats3(toks: &[&str], what: &str) -> std::result::Result<[f32; 3], String> {
    if toks.len() < 3 {
        return Err(format!("{what} needs 3 numbers, got {}", toks.len()));
    }
    let mut v = [0.0_f32; 3];
    for (k, t) in toks[..3].iter().enumerate() {
        v[k] = t
            .parse()
            .map_err(|_| format!("{what} component {t:?} is not a number"))?;
    }
    Ok(v)
}

/// Parses OBJ text (see the module docs); `path` only names the file in errors.
pub fn parse_obj(text: &str, path: &Path) -> Result<(Mesh, MeshReport)> {
    let mut v: Vec<[f32; 3]> = Vec::new();
    let mut vn: Vec<[f32; 3]> = Vec::new();
    let mut vt_count = 0_usize;
    // (position index, normal index) -> output vertex.
    let mut map: HashMap<(usize, Option<usize>), u32> = HashMap::new();
    let mut out_p: Vec<[f32; 3]> = Vec::new();
    let mut out_n: Vec<Option<[f32; 3]>> = Vec::new();
    let mut tris: Vec<[u32; 3]> = Vec::new();
    for (ln, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("");
        let toks: Vec<&str> = line.split_whitespace().collect();
        let Some((&head, rest)) = toks.split_first() else {
            continue;
        };
        let at = |msg: String| bad(path, format!("line {}: {msg}", ln + 1));
        match head {
            "v" => v.push(floats3(rest, "v").map_err(at)?),
            "vn" => vn.push(floats3(rest, "vn").map_err(at)?),
            "vt" => vt_count += 1,
            "f" => {
                if rest.len() < 3 {
                    return Err(at(format!("face has {} corners (3 needed)", rest.len())));
                }
                let mut corners = Vec::with_capacity(rest.len());
                for c in rest {
                    let parts: Vec<&str> = c.split('/').collect();
                    if parts.len() > 3 || parts[0].is_empty() {
                        return Err(at(format!(
                            "face corner {c:?} is not v, v/vt, v//vn or v/vt/vn"
                        )));
                    }
                    let pi = obj_index(parts[0], v.len(), "vertex").map_err(&at)?;
                    if let Some(t) = parts.get(1).filter(|t| !t.is_empty()) {
                        obj_index(t, vt_count, "texture").map_err(&at)?;
                    }
                    let ni = match parts.get(2).filter(|t| !t.is_empty()) {
                        Some(t) => Some(obj_index(t, vn.len(), "normal").map_err(&at)?),
                        None => None,
                    };
                    let id = *map.entry((pi, ni)).or_insert_with(|| {
                        out_p.push(v[pi]);
                        out_n.push(ni.map(|k| vn[k]));
                        (out_p.len() - 1) as u32
                    });
                    corners.push(id);
                }
                for k in 1..corners.len() - 1 {
                    tris.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if tris.is_empty() {
        return Err(bad(path, "no faces ('f' statements) in the file"));
    }
    let normals = out_n.into_iter().collect::<Option<Vec<_>>>();
    Mesh::new(out_p, normals, tris).map_err(|e| bad(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    fn p() -> &'static Path {
        Path::new("test.obj")
    }

    const SQUARE_V: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n";

    #[test]
    fn obj_all_corner_forms_give_the_same_square() {
        let forms = [
            "f 1 2 3 4\n",
            "vt 0 0\nf 1/1 2/1 3/1 4/1\n",
            "vn 0 0 1\nf 1//1 2//1 3//1 4//1\n",
            "vt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\n",
            "vn 0 0 1\nf -4//-1 -3//-1 -2//-1 -1//-1\n",
        ];
        for (k, f) in forms.iter().enumerate() {
            let text = format!("# comment\no square\n{SQUARE_V}s off\n{f}");
            let (m, r) = parse_obj(&text, p()).unwrap();
            assert_eq!(m.positions.len(), 4, "form {k}");
            // Fan triangulation from the first corner.
            assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]], "form {k}");
            // Forms 0 and 1 have no normals: computed (+z for a CCW square) and reported.
            assert_eq!(r.normals_computed, k < 2, "form {k}");
            assert!(m.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]), "form {k}");
        }
    }

    #[test]
    fn obj_negative_indices_are_relative_to_the_latest_vertex() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nv 6 5 5\nv 5 6 5\nf -3 -2 -1\n";
        let (m, _) = parse_obj(text, p()).unwrap();
        assert_eq!(m.triangles.len(), 2);
        assert_eq!(m.positions[m.triangles[1][0] as usize], [5.0, 5.0, 5.0]);
    }

    #[test]
    fn obj_position_with_two_normals_is_split() {
        // Two triangles share the edge 1-2 but give it different normals (a crease).
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvn 0 0.6 0.8\n\
                    f 1//1 2//1 3//1\nf 2//2 4//2 3//2\n";
        let (m, r) = parse_obj(text, p()).unwrap();
        assert_eq!(m.positions.len(), 6);
        assert!(!r.normals_computed);
        assert_eq!(m.normals[3], [0.0, 0.6, 0.8]);
    }

    #[test]
    fn obj_nan_vertex_and_degenerate_face_are_skipped_and_counted() {
        let text = format!("{SQUARE_V}v nan 0 0\nf 1 2 3\nf 1 2 5\nf 1 1 2\nf 1 2 2\n");
        let (m, r) = parse_obj(&text, p()).unwrap();
        assert_eq!(m.triangles.len(), 1);
        assert_eq!((r.skipped_degenerate, r.skipped_non_finite), (2, 1));
    }

    #[test]
    fn obj_malformed_lines_are_bad_file_naming_the_line() {
        for (text, line) in [
            ("v 0 0\n", 1),
            ("v 0 0 0\nv 1 0 0\nv 0 x 0\n", 3),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", 4),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", 4),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2\n", 5),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2//1 3//1\n", 4),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/a 2 3\n", 4),
        ] {
            match parse_obj(text, p()) {
                Err(Error::BadFile { msg, .. }) => {
                    assert!(msg.starts_with(&format!("line {line}:")), "{text:?}: {msg}");
                }
                other => panic!("{text:?}: expected BadFile, got {other:?}"),
            }
        }
        assert!(matches!(
            parse_obj("v 0 0 0\n", p()),
            Err(Error::BadFile { .. })
        ));
    }
}
