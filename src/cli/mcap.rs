//! `palpate mcap`: a recording's inspection ([`palpate::record::info`]), export for
//! ParaView and pandas ([`palpate::replay::export`]) and recovery
//! ([`palpate::record::recover`]).

use std::path::PathBuf;

/// The MCAP tools.
#[derive(clap::Subcommand)]
pub enum McapCmd {
    /// Channels, counts, duration, attachments and metadata of a file.
    Info {
        /// The MCAP file.
        file: PathBuf,
    },
    /// Export a recording for ParaView and pandas: a VTU series with its .pvd
    /// (displacement, velocity, and stress for the FEM materials; rebuilt by a
    /// verified replay) and CSV files (wrenches, contacts, loop events).
    Export {
        /// The MCAP file (a Palpate recording).
        file: PathBuf,
        /// Folder for the VTU frames and session.pvd.
        #[arg(long, value_name = "DIR")]
        vtu: Option<PathBuf>,
        /// Folder for wrenches.csv, contacts.csv and events.csv.
        #[arg(long, value_name = "DIR")]
        csv: Option<PathBuf>,
    },
    /// Rebuild a readable, indexed file from one cut short (a killed recorder, a full disk).
    Recover {
        /// The damaged file.
        input: PathBuf,
        /// Where to write the recovered one.
        output: PathBuf,
    },
}

/// Runs `palpate mcap <cmd>`.
pub fn run(cmd: McapCmd) -> anyhow::Result<()> {
    match cmd {
        McapCmd::Info { file } => out!("{}", palpate::record::info::info(&file)?),
        McapCmd::Export { file, vtu, csv } => {
            let r = palpate::replay::export::export(
                &file,
                &palpate::replay::export::ExportOptions { vtu, csv },
            )?;
            outln!("{}", serde_json::to_string_pretty(&r)?);
        }
        McapCmd::Recover { input, output } => {
            let r = palpate::record::recover::recover(&input, &output)?;
            eprintln!(
                "palpate: {} -> {}: {} messages, {} channels, {} attachments kept{}",
                input.display(),
                output.display(),
                r.messages,
                r.channels,
                r.attachments,
                match &r.stopped {
                    Some(e) => format!(" (the input stops being readable there: {e})"),
                    None if r.was_complete => " (the input was complete)".into(),
                    None => " (the input had no footer)".into(),
                }
            );
            outln!("{}", serde_json::to_string_pretty(&r)?);
        }
    }
    Ok(())
}
