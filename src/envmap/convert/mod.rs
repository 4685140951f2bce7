//! Conversions between environment maps: any kind to any kind by stratified resampling
//! ([`resample`], with the lat-long → sphere-map route), the lat-long → cube kernels
//! ([`latlong_to_cube`], and [`cube_upright`] for the unrotated cube), the fused lat-long → sphere-map and equal-area octahedral kernel
//! ([`latlong_to_square`]), the footprint-following build ([`footprint`]) and the seed's
//! tessellated cube → sphere-map route ([`cube_tessellated`]).

pub mod cube_tessellated;
pub mod cube_upright;
pub mod footprint;
pub mod latlong_to_cube;
pub mod latlong_to_square;
pub mod resample;
