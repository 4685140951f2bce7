//! Arbitrary bytes as a .obj file through `read_mesh` (OBJ, then the mesh gate): a mesh or an
//! error, never a panic, a hang or an allocation past the guard, and a mesh that is valid.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = common::input_file(data, "obj");
    if let Ok((m, _)) = spheremap::geometry::mesh::files::read_mesh(&path) {
        common::check_mesh(&m);
    }
});
