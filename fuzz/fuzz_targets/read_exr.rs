//! Arbitrary bytes as a .exr file through `read_image` (EXR): an image or an error, never a
//! panic, a hang or an allocation past the memory guard, and an image that is consistent.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = common::input_file(data, "exr");
    if let Ok(img) = spheremap::image::files::read_image(&path, None) {
        common::check_image(&img);
    }
});
