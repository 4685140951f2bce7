//! Arbitrary bytes as an OBJ or PLY mesh (the first byte picks the format): the parsers must
//! return a mesh or an error, never panic, hang or allocate past the guard, and a mesh they
//! return must be valid (every index in range, unit normals, one normal per position).
#![no_main]

use libfuzzer_sys::fuzz_target;
use spheremap::geometry::mesh::{obj::parse_obj, ply::parse_ply};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let parsed = if pick % 2 == 0 {
        parse_obj(&String::from_utf8_lossy(bytes), Path::new("fuzz.obj"))
    } else {
        parse_ply(bytes, Path::new("fuzz.ply"))
    };
    if let Ok((m, _)) = parsed {
        assert_eq!(m.normals.len(), m.positions.len());
        let n = m.positions.len();
        assert!(m.triangles.iter().flatten().all(|&i| (i as usize) < n));
        for v in &m.normals {
            let len = v.iter().map(|c| f64::from(*c).powi(2)).sum::<f64>().sqrt();
            assert!((len - 1.0).abs() < 1e-5, "normal {v:?}");
        }
    }
});
