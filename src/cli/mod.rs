//! The binary's commands, one file each: each command's arguments (a clap `Args`
//! struct or `Subcommand` enum) beside the function that runs it. The library's
//! jobs print nothing; these print their reports and tables through `out!` and
//! `outln!`, which a closed pipe ends quietly. `main.rs` parses the command line
//! and dispatches.

pub mod bench;
pub mod mcap;
pub mod mesh;
pub mod render;
pub mod replay;
pub mod serve;
pub mod simulate;

/// Writes a command's JSON report to `path` when one was asked for (`--report`,
/// `--stats`); an error names the file.
pub fn write_report(path: Option<&std::path::Path>, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    if let Some(p) = path {
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
