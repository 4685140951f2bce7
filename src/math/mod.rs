//! Numeric building blocks: directions and their float types ([`direction`]), the mirror
//! reflection ([`reflect`]), fast elementary functions ([`fastmath`]), run-time SIMD levels
//! and buffers ([`simd`]), and multithreaded element-wise passes ([`batch`]); for the glossy
//! and diffuse materials the microfacet distributions ([`microfacet`]), shading frames
//! ([`onb`]) and reproducible random numbers ([`rng`]).

pub mod batch;
pub mod direction;
pub mod fastmath;
pub mod microfacet;
pub mod onb;
pub mod reflect;
pub mod rng;
pub mod simd;

#[cfg(test)]
mod proptests;
