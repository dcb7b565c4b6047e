//! The command-line jobs behind `palpate` (headless simulation, mesh tools). The
//! binary parses arguments and calls these; they return data and errors, and print
//! only through the writers they are given.

pub mod render;
pub mod simulate;
