//! `spheremap`: the classic sphere-map environment-mapping approximation, the exact
//! lookups it approximates, and a small reflection renderer to measure the difference.
//!
//! The core is pure Rust (no Python): every function here works on plain slices and
//! small structs, so `cargo test` exercises it without an interpreter. The Python
//! binding layer lives in [`bindings`] alone, behind the `python` feature.
//!
//! Conventions are written once, beside the code that implements them:
//! - eye space and the GL sphere map: [`sphere_gl`];
//! - Mitsuba's lat-long envmap and its pixel rule: [`latlong_mitsuba`];
//! - image orientation (row 0 at the top) and pixel centres: [`image`];
//! - Mitsuba's perspective camera: [`camera`].

pub mod batch;
pub mod bvh;
pub mod camera;
pub mod cube_tessellated;
pub mod direction;
pub mod envmap;
pub mod error;
pub mod exr_io;
pub mod fastmath;
pub mod filtered;
pub mod image;
pub mod image_files;
pub mod latlong_mitsuba;
pub mod limits;
pub mod mesh;
pub mod mesh_gen;
pub mod mesh_io;
pub mod method;
pub mod mip;
pub mod mirror_sphere;
pub mod param;
pub mod png_io;
pub mod reflect;
pub mod reflection_field;
pub mod render;
pub mod resample;
pub mod shape;
pub mod simd;
pub mod sphere_gl;
pub mod util;

#[cfg(test)]
mod proptests;

#[cfg(feature = "python")]
pub mod bindings;

pub use error::{Error, Result};
