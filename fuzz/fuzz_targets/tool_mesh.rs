//! A tool's surface mesh, as a scene's `shape: {mesh: {path: ...}}` builds it (read,
//! then handed to parry as a triangle mesh): the first byte picks the format (even:
//! STL, ASCII or binary; odd: Wavefront OBJ), the rest is the file.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::tool_mesh(data));
}
