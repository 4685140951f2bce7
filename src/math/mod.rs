//! Numeric building blocks: directions and their float types ([`direction`]), the mirror
//! reflection ([`reflect`]), fast elementary functions ([`fastmath`]), run-time SIMD levels
//! and buffers ([`simd`]), and multithreaded element-wise passes ([`batch`]).

pub mod batch;
pub mod direction;
pub mod fastmath;
pub mod reflect;
pub mod simd;

#[cfg(test)]
mod proptests;
