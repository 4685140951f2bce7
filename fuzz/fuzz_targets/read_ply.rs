//! Arbitrary bytes as a .ply file through `read_mesh` (PLY, then the mesh gate): a mesh or an
//! error, never a panic, a hang or an allocation past the guard, and a mesh that is valid.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = common::input_file(data, "ply");
    if let Ok((m, _)) = spheremap::geometry::mesh::files::read_mesh(&path) {
        common::check_mesh(&m);
    }
});
