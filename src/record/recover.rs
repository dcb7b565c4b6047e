//! `palpate mcap recover IN OUT`: a readable, indexed copy of a file cut short (a
//! killed recorder, a full disk). Everything up to the first damaged or missing
//! record is kept: schemas and channels with their ids, messages with their times,
//! attachments, metadata; the open chunk a killed writer leaves is lost (at most
//! [`super::FLUSH_INTERVAL`] of recording).

use super::read::{read_file, Contents, ReadError};
use std::io::BufWriter;
use std::path::Path;

/// What a recovery kept.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Recovered {
    /// Messages kept.
    pub messages: usize,
    /// Channels.
    pub channels: usize,
    /// Attachments.
    pub attachments: usize,
    /// Metadata records.
    pub metadata: usize,
    /// Log time of the last message kept (ns).
    pub last_log_time: u64,
    /// Whether the input was already complete.
    pub was_complete: bool,
    /// Why the input's reading stopped, if it was damaged.
    pub stopped: Option<String>,
}

/// Error of [`recover`].
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The input could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output could not be written.
    #[error("{path}: {msg}")]
    Write {
        /// File.
        path: String,
        /// Cause.
        msg: String,
    },
}

/// Writes `c` as a complete MCAP file (zstd chunks, full summary).
pub fn write_contents(c: &Contents, out: &Path) -> Result<(), RecoverError> {
    let werr = |e: &dyn std::fmt::Display| RecoverError::Write {
        path: out.display().to_string(),
        msg: e.to_string(),
    };
    let file = std::fs::File::create(out).map_err(|e| werr(&e))?;
    let mut w = mcap::WriteOptions::new()
        .profile(c.profile.clone())
        .library(if c.library.is_empty() {
            format!("palpate {}", env!("CARGO_PKG_VERSION"))
        } else {
            c.library.clone()
        })
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(BufWriter::new(file))
        .map_err(|e| werr(&e))?;
    for (id, s) in &c.schemas {
        w.add_schema_with_id(*id, &s.name, &s.encoding, &s.data)
            .map_err(|e| werr(&e))?;
    }
    for (id, ch) in &c.channels {
        w.add_channel_with_id(*id, ch.schema_id, &ch.topic, &ch.encoding, &ch.metadata)
            .map_err(|e| werr(&e))?;
    }
    for a in &c.attachments {
        w.attach(&mcap::Attachment {
            log_time: a.log_time,
            create_time: a.create_time,
            name: a.name.clone(),
            media_type: a.media_type.clone(),
            data: std::borrow::Cow::Borrowed(&a.data),
        })
        .map_err(|e| werr(&e))?;
    }
    for (name, m) in &c.metadata {
        w.write_metadata(&mcap::records::Metadata {
            name: name.clone(),
            metadata: m.clone(),
        })
        .map_err(|e| werr(&e))?;
    }
    for m in &c.messages {
        if !c.channels.contains_key(&m.channel) {
            continue;
        }
        let h = mcap::records::MessageHeader {
            channel_id: m.channel,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&h, &m.data)
            .map_err(|e| werr(&e))?;
    }
    w.finish().map_err(|e| werr(&e))?;
    Ok(())
}

/// Recovers `input` into `output`.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecoverError> {
    let c = read_file(input)?;
    write_contents(&c, output)?;
    Ok(Recovered {
        messages: c.messages.len(),
        channels: c.channels.len(),
        attachments: c.attachments.len(),
        metadata: c.metadata.len(),
        last_log_time: c.messages.iter().map(|m| m.log_time).max().unwrap_or(0),
        was_complete: c.complete,
        stopped: c.stopped,
    })
}
