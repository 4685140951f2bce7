//! `spheremap`: the classic sphere-map environment-mapping approximation, the exact
//! lookups it approximates, and a small reflection renderer to measure the difference.
//!
//! The core is pure Rust (no Python): every function here works on plain slices and
//! small structs, so `cargo test` exercises it without an interpreter. The Python
//! binding layer lives in `bindings` alone, behind the `python` feature.
//!
//! # The tree, one concept per file
//! - [`error`]: the one error type, by kind;
//! - [`math`]: directions and float types, the reflection, fast elementary functions, SIMD
//!   levels, multithreaded element-wise passes (and their property tests);
//! - [`image`]: images and bilinear sampling, with EXR, PNG and the other image files;
//! - [`envmap`]: environment maps; [`envmap::param`] has one file per parametrization,
//!   holding both its formulas and its `Parametrization`; [`envmap::convert`] resamples
//!   between kinds; [`envmap::filter`] the mip pyramid and the filtered lookups;
//! - [`geometry`]: the `Shape` interface, the analytic sphere, triangle meshes (the gate,
//!   OBJ/PLY files, generators, the BVH);
//! - [`render`]: the reflection renderer, its camera, methods, fast kernels, the reflection
//!   field and the mirror-sphere API;
//! - [`util`]: the worker pool, atomic file writes, the memory guard;
//! - `bindings` (feature `python`): the Python module, one file per folder above.
//!
//! # Conventions, each written once beside the code that implements it
//! - eye space and the GL sphere map: [`envmap::param::sphere_gl`];
//! - Mitsuba's lat-long envmap and its pixel rule: [`envmap::param::latlong_mitsuba`];
//! - image orientation (row 0 at the top) and pixel centres: [`image`];
//! - Mitsuba's perspective camera: [`render::camera`];
//! - the worker pool, pinning and the fork rule: [`util::threads`];
//! - atomic writes: [`util::atomic`].

pub mod envmap;
pub mod error;
pub mod geometry;
pub mod image;
pub mod math;
pub mod render;
pub mod util;

#[cfg(feature = "python")]
pub mod bindings;

pub use error::{Error, Result};
