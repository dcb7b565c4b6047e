//! A scene file, and `--set` overrides: the input is the YAML text, then, after a
//! NUL byte, one `key.path=value` override per line. Parsed and built as
//! `simulate --scene` builds it (relative paths from launch_configs/scenes).
fn main() {
    let base = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_configs/scenes");
    afl::fuzz!(|data: &[u8]| {
        let (text, sets) = match data.iter().position(|&b| b == 0) {
            Some(i) => (&data[..i], &data[i + 1..]),
            None => (data, &[][..]),
        };
        let (Ok(text), Ok(sets)) = (std::str::from_utf8(text), std::str::from_utf8(sets)) else {
            return;
        };
        let overrides: Vec<String> = sets.lines().map(str::to_string).collect();
        if let Ok((file, _)) = palpate::scene::parse_as_run(text, "fuzz.yaml", &overrides) {
            let _ = palpate::scene::build(file, text, "fuzz.yaml", &base);
        }
    });
}
