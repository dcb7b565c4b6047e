//! A scene file, and `--set` overrides: the input is the YAML text, then, after a
//! NUL byte, one `key.path=value` override per line. Parsed and built as
//! `simulate --scene` builds it (relative paths from launch_configs/scenes).
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::scene_yaml(data));
}
