//! Process-level services of the core: its worker pool ([`threads`]), atomic file writes
//! ([`atomic`]) and the memory guard ([`limits`]).

pub mod atomic;
pub mod limits;
pub mod threads;
