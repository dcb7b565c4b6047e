//! A Gmsh 4.1 file, ASCII or binary, as `palpate mesh info` reads it.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        let _ = palpate::mesh::io::gmsh::parse(data, std::path::Path::new("fuzz.msh"));
    });
}
