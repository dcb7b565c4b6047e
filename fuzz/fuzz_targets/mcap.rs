//! A recording, as `mcap info`, `mcap recover` and `replay` read it.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        let _ = palpate::record::read::read_bytes(data);
    });
}
