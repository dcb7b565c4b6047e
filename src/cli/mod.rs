//! The binary's larger commands, one file each (the library's jobs print nothing;
//! these print their tables through `out!` and `outln!`, which a closed pipe ends
//! quietly). `main.rs` parses the command line and dispatches.

pub mod bench;
pub mod mesh;
