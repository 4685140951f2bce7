//! Arbitrary bytes as an EXR, HDR or PNG file (the first byte picks the extension, so each
//! decoder sees every input): `read_image` must return an image or an error, never panic,
//! hang or allocate past the memory guard, and an image it returns must be consistent.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::io::Write;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let ext = ["exr", "hdr", "png"][usize::from(pick) % 3];
    // One file per process, rewritten each run (tmpfs where there is one).
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        std::path::PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let path = dir.join(format!("spheremap-fuzz-{}.{ext}", std::process::id()));
    std::fs::File::create(&path)
        .and_then(|mut f| f.write_all(bytes))
        .expect("the fuzz input file can be written");
    if let Ok(img) = spheremap::image::files::read_image(&path, None) {
        assert_eq!(img.data.len(), img.width * img.height * img.channels);
        assert!(img.width > 0 && img.height > 0);
    }
});
