//! `palpate mcap recover IN OUT`: a readable, indexed copy of a file cut short (a
//! killed recorder, a full disk). Everything up to the first damaged or missing
//! record is kept: schemas and channels with their ids, messages with their times,
//! attachments, metadata; the open chunk a killed writer leaves is lost (at most
//! [`super::FLUSH_INTERVAL`] of recording).

use super::read::{self, Contents, Item, ReadError, Stream};
use std::collections::BTreeSet;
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

type Writer = mcap::Writer<BufWriter<std::fs::File>>;

/// A complete MCAP writer on `out` (zstd chunks, full summary, the chunk indexes
/// spilled to an unnamed file beside it), with `c`'s profile and library.
fn writer(profile: &str, library: &str, out: &Path) -> Result<Writer, RecoverError> {
    let werr = |e: &dyn std::fmt::Display| RecoverError::Write {
        path: out.display().to_string(),
        msg: e.to_string(),
    };
    let file = std::fs::File::create(out).map_err(|e| werr(&e))?;
    let mut w = mcap::WriteOptions::new()
        .profile(profile)
        .library(if library.is_empty() {
            format!("palpate {}", env!("CARGO_PKG_VERSION"))
        } else {
            library.to_string()
        })
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(BufWriter::new(file))
        .map_err(|e| werr(&e))?;
    w.spill_chunk_indexes(super::spill_file_beside(out).map_err(|e| werr(&e))?);
    Ok(w)
}

/// The schemas and channels a copy has written, by id.
#[derive(Default)]
struct Known {
    schemas: BTreeSet<u16>,
    channels: BTreeSet<u16>,
}

/// Writes one item of a file being copied; messages of a channel not yet seen are
/// left out, as a reader could not decode them.
fn write_item(w: &mut Writer, it: &Item, known: &mut Known) -> Result<(), mcap::McapError> {
    let Known { schemas, channels } = known;
    match it {
        Item::Header { .. } => {}
        Item::Schema(id, s) => {
            w.add_schema_with_id(*id, &s.name, &s.encoding, &s.data)?;
            schemas.insert(*id);
        }
        Item::Channel(id, ch) => {
            // A channel whose schema has not come is left out with its messages.
            if ch.schema_id == 0 || schemas.contains(&ch.schema_id) {
                w.add_channel_with_id(*id, ch.schema_id, &ch.topic, &ch.encoding, &ch.metadata)?;
                channels.insert(*id);
            }
        }
        Item::Message(m) => {
            if channels.contains(&m.channel) {
                let h = mcap::records::MessageHeader {
                    channel_id: m.channel,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                };
                w.write_to_known_channel(&h, &m.data)?;
            }
        }
        Item::Attachment(a) => w.attach(&mcap::Attachment {
            log_time: a.log_time,
            create_time: a.create_time,
            name: a.name.clone(),
            media_type: a.media_type.clone(),
            data: std::borrow::Cow::Borrowed(&a.data),
        })?,
        Item::Metadata(name, m) => w.write_metadata(&mcap::records::Metadata {
            name: name.clone(),
            metadata: m.clone(),
        })?,
    }
    Ok(())
}

/// Writes `c` as a complete MCAP file (zstd chunks, full summary).
pub fn write_contents(c: &Contents, out: &Path) -> Result<(), RecoverError> {
    let werr = |e: &dyn std::fmt::Display| RecoverError::Write {
        path: out.display().to_string(),
        msg: e.to_string(),
    };
    let mut w = writer(&c.profile, &c.library, out)?;
    let mut known = Known::default();
    let items = c
        .schemas
        .iter()
        .map(|(id, s)| Item::Schema(*id, s.clone()))
        .chain(
            c.channels
                .iter()
                .map(|(id, ch)| Item::Channel(*id, ch.clone())),
        )
        .chain(c.attachments.iter().cloned().map(Item::Attachment))
        .chain(
            c.metadata
                .iter()
                .cloned()
                .map(|(n, m)| Item::Metadata(n, m)),
        )
        .chain(c.messages.iter().cloned().map(Item::Message));
    for it in items {
        write_item(&mut w, &it, &mut known).map_err(|e| werr(&e))?;
    }
    w.finish().map_err(|e| werr(&e))?;
    Ok(())
}

/// Recovers `input` into `output`, record by record in file order (bounded memory:
/// one chunk at a time).
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecoverError> {
    let werr = |e: &dyn std::fmt::Display| RecoverError::Write {
        path: output.display().to_string(),
        msg: e.to_string(),
    };
    let mut st = Stream::open(input)?;
    // The copy is written while the input is read: the output must be another file.
    if same_file(input, output) {
        return Err(RecoverError::Write {
            path: output.display().to_string(),
            msg: "is the input file itself: recover into another file (the input is read while the copy is written)".into(),
        });
    }
    let mut w: Option<Writer> = None;
    let mut known = Known::default();
    let mut r = Recovered {
        messages: 0,
        channels: 0,
        attachments: 0,
        metadata: 0,
        last_log_time: 0,
        was_complete: false,
        stopped: None,
    };
    for it in st.by_ref() {
        if w.is_none() {
            // The header comes first in any file that starts as MCAP.
            let (profile, library) = match &it {
                Item::Header { profile, library } => (profile.as_str(), library.as_str()),
                _ => ("", ""),
            };
            w = Some(writer(profile, library, output)?);
        }
        let wr = w.as_mut().expect("made above");
        write_item(wr, &it, &mut known).map_err(|e| werr(&e))?;
        match &it {
            Item::Message(m) if known.channels.contains(&m.channel) => {
                r.messages += 1;
                r.last_log_time = r.last_log_time.max(m.log_time);
            }
            Item::Channel(id, _) if known.channels.contains(id) => r.channels += 1,
            Item::Attachment(_) => r.attachments += 1,
            Item::Metadata(..) => r.metadata += 1,
            _ => {}
        }
    }
    let mut w = match w {
        Some(w) => w,
        None => writer("", "", output)?,
    };
    w.finish().map_err(|e| werr(&e))?;
    read::io_result(&mut st, input)?;
    r.was_complete = st.complete();
    r.stopped = st.stopped().map(str::to_string);
    Ok(r)
}

/// Whether `a` and `b` are one file (the same device and inode), when both exist.
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}
