//! Process-level services of the core: its worker pool ([`threads`]).

pub mod threads;
