//! Reading a recording whole, complete or cut short: every record up to the first
//! that is damaged or missing, chunks decompressed. `mcap info`, `mcap recover` and
//! `replay` all read through here.

use std::collections::BTreeMap;
use std::path::Path;

/// A schema.
#[derive(Debug, Clone)]
pub struct SchemaRec {
    /// Name (`pkg/msg/Type`).
    pub name: String,
    /// Encoding (`ros2msg`).
    pub encoding: String,
    /// Definition.
    pub data: Vec<u8>,
}

/// A channel.
#[derive(Debug, Clone)]
pub struct ChannelRec {
    /// Topic.
    pub topic: String,
    /// Schema id (0: none).
    pub schema_id: u16,
    /// Message encoding (`cdr`).
    pub encoding: String,
    /// Metadata (`offered_qos_profiles`).
    pub metadata: BTreeMap<String, String>,
}

/// A message.
#[derive(Debug, Clone)]
pub struct MessageRec {
    /// Channel id.
    pub channel: u16,
    /// Sequence (Palpate's outputs: the tick).
    pub sequence: u32,
    /// Log time (ns).
    pub log_time: u64,
    /// Publish time (ns).
    pub publish_time: u64,
    /// CDR bytes.
    pub data: Vec<u8>,
}

/// An attachment.
#[derive(Debug, Clone)]
pub struct AttachmentRec {
    /// Name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Log time (ns).
    pub log_time: u64,
    /// Create time (ns).
    pub create_time: u64,
    /// Bytes.
    pub data: Vec<u8>,
}

/// Everything readable in a file.
#[derive(Debug, Clone, Default)]
pub struct Contents {
    /// Profile of the header (`ros2`).
    pub profile: String,
    /// Library that wrote it.
    pub library: String,
    /// Schemas by id.
    pub schemas: BTreeMap<u16, SchemaRec>,
    /// Channels by id.
    pub channels: BTreeMap<u16, ChannelRec>,
    /// Messages in file order.
    pub messages: Vec<MessageRec>,
    /// Attachments.
    pub attachments: Vec<AttachmentRec>,
    /// Metadata records (name, map).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Whether the file ends with a footer and the end magic.
    pub complete: bool,
    /// Why reading stopped before the end, for a damaged or truncated file.
    pub stopped: Option<String>,
}

/// Error of [`read_file`].
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// Could not read.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Not an MCAP file at all.
    #[error("{path}: not an MCAP file ({msg})")]
    NotMcap {
        /// File.
        path: String,
        /// What was found.
        msg: String,
    },
}

impl Contents {
    /// The id of the channel on `topic`.
    pub fn channel_id(&self, topic: &str) -> Option<u16> {
        self.channels
            .iter()
            .find(|(_, c)| c.topic == topic)
            .map(|(id, _)| *id)
    }
    /// A metadata record by name.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }
    /// The schema name of a channel.
    pub fn type_of(&self, channel: u16) -> &str {
        self.channels
            .get(&channel)
            .and_then(|c| self.schemas.get(&c.schema_id))
            .map(|s| s.name.as_str())
            .unwrap_or("")
    }
}

/// Reads every record of an MCAP file that can be read.
pub fn read_file(path: &Path) -> Result<Contents, ReadError> {
    let pstr = path.display().to_string();
    let buf = std::fs::read(path).map_err(|e| ReadError::Io {
        path: pstr.clone(),
        source: e,
    })?;
    read_bytes(&buf).map_err(|msg| ReadError::NotMcap { path: pstr, msg })
}

/// As [`read_file`], from bytes; `Err` only when the start is not MCAP.
pub fn read_bytes(buf: &[u8]) -> Result<Contents, String> {
    use mcap::records::Record;
    if buf.len() < 8 || &buf[..8] != mcap::MAGIC {
        return Err("it does not start with the MCAP magic".into());
    }
    let mut c = Contents {
        complete: buf.len() >= 16 && &buf[buf.len() - 8..] == mcap::MAGIC,
        ..Default::default()
    };
    let opts = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
    let reader =
        mcap::read::ChunkFlattener::new_with_options(buf, opts).map_err(|e| e.to_string())?;
    let mut in_summary = false;
    for r in reader {
        let rec = match r {
            Ok(rec) => rec,
            Err(e) => {
                c.stopped = Some(e.to_string());
                c.complete = false;
                break;
            }
        };
        match rec {
            Record::Header(h) => {
                c.profile = h.profile;
                c.library = h.library;
            }
            Record::Schema { header, data } => {
                c.schemas.entry(header.id).or_insert(SchemaRec {
                    name: header.name,
                    encoding: header.encoding,
                    data: data.into_owned(),
                });
            }
            Record::Channel(ch) => {
                c.channels.entry(ch.id).or_insert(ChannelRec {
                    topic: ch.topic,
                    schema_id: ch.schema_id,
                    encoding: ch.message_encoding,
                    metadata: ch.metadata,
                });
            }
            Record::Message { header, data } if !in_summary => c.messages.push(MessageRec {
                channel: header.channel_id,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            }),
            Record::Attachment { header, data, .. } if !in_summary => {
                c.attachments.push(AttachmentRec {
                    name: header.name,
                    media_type: header.media_type,
                    log_time: header.log_time,
                    create_time: header.create_time,
                    data: data.into_owned(),
                })
            }
            Record::Metadata(m) if !in_summary => c.metadata.push((m.name, m.metadata)),
            Record::DataEnd(_) => in_summary = true,
            Record::Footer(_) => break,
            _ => {}
        }
    }
    Ok(c)
}
