//! Process-level services of the core: its worker pool ([`threads`]) and atomic file
//! writes ([`atomic`]).

pub mod atomic;
pub mod threads;
