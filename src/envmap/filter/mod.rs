//! Filtered lookups: the mip pyramid ([`mip`]) and the trilinear and EWA lookups that read
//! it with screen-space differentials ([`filtered`]).

pub mod filtered;
pub mod mip;
