//! A tool's surface mesh, as a scene's `shape: {mesh: {path: ...}}` builds it (read,
//! then handed to parry as a triangle mesh): the first byte picks the format (even:
//! STL, ASCII or binary; odd: Wavefront OBJ), the rest is the file.
mod common;
use palpate::contact::tool::ShapeSpec;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Some((&pick, body)) = data.split_first() else {
            return;
        };
        let name = if pick % 2 == 0 {
            "fuzz.stl"
        } else {
            "fuzz.obj"
        };
        let spec = ShapeSpec::Mesh {
            path: common::file(name, body),
            scale: 1.0,
        };
        let _ = spec.build(common::dir());
    });
}
