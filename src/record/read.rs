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

/// The most bytes one chunk may decompress to. Palpate's writer closes a chunk every
/// 100 ms (well under 1 MiB), `ros2 bag` at 4 MiB; a chunk that claims more is
/// damaged or hostile and is not decompressed.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// A bounded reader of one record's fields: every length read from the data is
/// checked against what remains before it is used, so no field can claim more than
/// the record holds.
struct Fields<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Fields<'a> {
    fn new(data: &'a [u8]) -> Self {
        Fields { data, pos: 0 }
    }
    fn left(&self) -> usize {
        self.data.len() - self.pos
    }
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        if n > self.left() as u64 {
            return Err(format!(
                "{what} needs {n} bytes, the record has {} left",
                self.left()
            ));
        }
        let b = &self.data[self.pos..self.pos + n as usize];
        self.pos += n as usize;
        Ok(b)
    }
    fn u16(&mut self, what: &str) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2, what)?.try_into().unwrap()))
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    fn string(&mut self, what: &str) -> Result<String, String> {
        let n = self.u32(what)?;
        let b = self.take(n as u64, what)?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
    }
    fn bytes_u32(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)?;
        self.take(n as u64, what)
    }
    fn bytes_u64(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u64(what)?;
        self.take(n, what)
    }
    fn rest(&mut self) -> &'a [u8] {
        let b = &self.data[self.pos..];
        self.pos = self.data.len();
        b
    }
    fn string_map(&mut self, what: &str) -> Result<BTreeMap<String, String>, String> {
        let mut m = Fields::new(self.bytes_u32(what)?);
        let mut out = BTreeMap::new();
        while m.left() > 0 {
            let k = m.string(what)?;
            let v = m.string(what)?;
            out.insert(k, v);
        }
        Ok(out)
    }
}

/// Opcodes of the records read (the others, indexes and statistics, are skipped).
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const ATTACHMENT: u8 = 0x09;
    pub const METADATA: u8 = 0x0C;
    pub const DATA_END: u8 = 0x0F;
}

/// The records of `data` (the file after its magic, or a chunk's records), each
/// `(opcode, body, offset of the record in data)`; a length that runs past the end
/// stops it with an error naming the record.
fn records(data: &[u8]) -> impl Iterator<Item = Result<(u8, &[u8], usize), String>> + '_ {
    let mut pos = 0usize;
    let mut failed = false;
    std::iter::from_fn(move || {
        if failed || pos >= data.len() {
            return None;
        }
        let left = data.len() - pos;
        if &data[pos..] == mcap::MAGIC {
            return None; // the end magic after the footer
        }
        if left < 9 {
            failed = true;
            return Some(Err(format!(
                "the data ends inside a record header at byte {pos} ({left} bytes left)"
            )));
        }
        let opcode = data[pos];
        let len = u64::from_le_bytes(data[pos + 1..pos + 9].try_into().unwrap());
        if len > (left - 9) as u64 {
            failed = true;
            return Some(Err(format!(
                "record at byte {pos} (opcode 0x{opcode:02x}) declares {len} bytes, only {} follow",
                left - 9
            )));
        }
        let body = &data[pos + 9..pos + 9 + len as usize];
        let at = pos;
        pos += 9 + len as usize;
        Some(Ok((opcode, body, at)))
    })
}

/// A chunk's records, decompressed and checked against its declared size and CRC.
fn chunk_records(body: &[u8]) -> Result<Vec<u8>, String> {
    let mut f = Fields::new(body);
    f.u64("message_start_time")?;
    f.u64("message_end_time")?;
    let size = f.u64("uncompressed_size")?;
    let crc = f.u32("uncompressed_crc")?;
    let compression = f.string("compression")?;
    let data = f.bytes_u64("records")?;
    if size > MAX_CHUNK_BYTES {
        return Err(format!(
            "uncompressed_size {size}, more than the limit of {MAX_CHUNK_BYTES} (record::read::MAX_CHUNK_BYTES)"
        ));
    }
    // Read at most one byte more than declared, so a stream that holds more is
    // caught without decompressing it all; nothing is reserved from the header.
    let mut out = Vec::new();
    let r = match compression.as_str() {
        "" => {
            out.extend_from_slice(data);
            Ok(0)
        }
        "zstd" => zstd::stream::read::Decoder::new(data).and_then(|d| {
            std::io::Read::read_to_end(&mut std::io::Read::take(d, size + 1), &mut out)
        }),
        "lz4" => lz4::Decoder::new(data).and_then(|d| {
            std::io::Read::read_to_end(&mut std::io::Read::take(d, size + 1), &mut out)
        }),
        other => return Err(format!("unsupported compression '{other}'")),
    };
    r.map_err(|e| format!("{compression} data: {e}"))?;
    if out.len() as u64 != size {
        return Err(format!(
            "uncompressed_size says {size} bytes, the {compression} data holds {}{}",
            out.len().min(size as usize),
            if out.len() as u64 > size {
                " and more"
            } else {
                ""
            }
        ));
    }
    if crc != 0 && crc32fast::hash(&out) != crc {
        return Err("the CRC of its records does not match".into());
    }
    Ok(out)
}

/// As [`read_file`], from bytes; `Err` only when the start is not MCAP.
///
/// The records are read by Palpate itself, not by the `mcap` crate's reader, which
/// trusts lengths inside chunks (a 115-byte file could make it panic, abort or take
/// 3 GB): every length is checked against what remains of the file or the chunk,
/// and a chunk is decompressed only up to its declared size and
/// [`MAX_CHUNK_BYTES`]. Reading stops at the first damaged record, with
/// [`Contents::stopped`] saying which and why; what was read before it is kept.
pub fn read_bytes(buf: &[u8]) -> Result<Contents, String> {
    if buf.len() < 8 || &buf[..8] != mcap::MAGIC {
        return Err("it does not start with the MCAP magic".into());
    }
    let mut c = Contents {
        complete: buf.len() >= 16 && &buf[buf.len() - 8..] == mcap::MAGIC,
        ..Default::default()
    };
    let data = &buf[8..];
    let mut in_summary = false;
    'file: for r in records(data) {
        let (opcode, body, at) = match r {
            Ok(r) => r,
            Err(e) => {
                stop(&mut c, e);
                break;
            }
        };
        let at = at + 8;
        if opcode == op::FOOTER {
            break;
        }
        if opcode == op::CHUNK {
            let inner = match chunk_records(body) {
                Ok(d) => d,
                Err(e) => {
                    stop(&mut c, format!("chunk at byte {at}: {e}"));
                    break;
                }
            };
            for r in records(&inner) {
                let res = r.and_then(|(op, b, off)| {
                    record(&mut c, op, b, in_summary)
                        .map_err(|e| format!("record at byte {off} (opcode 0x{op:02x}): {e}"))
                });
                if let Err(e) = res {
                    stop(&mut c, format!("chunk at byte {at}: {e}"));
                    break 'file;
                }
            }
            continue;
        }
        if opcode == op::DATA_END {
            in_summary = true;
            continue;
        }
        if let Err(e) = record(&mut c, opcode, body, in_summary) {
            stop(
                &mut c,
                format!("record at byte {at} (opcode 0x{opcode:02x}): {e}"),
            );
            break;
        }
    }
    Ok(c)
}

/// Marks `c` as damaged at the record `msg` names.
fn stop(c: &mut Contents, msg: String) {
    c.stopped = Some(msg);
    c.complete = false;
}

/// Adds one record (not a chunk) to `c`.
fn record(c: &mut Contents, opcode: u8, body: &[u8], in_summary: bool) -> Result<(), String> {
    let mut f = Fields::new(body);
    match opcode {
        op::HEADER => {
            c.profile = f.string("profile")?;
            c.library = f.string("library")?;
        }
        op::SCHEMA => {
            let id = f.u16("schema id")?;
            let name = f.string("schema name")?;
            let encoding = f.string("schema encoding")?;
            let data = f.bytes_u32("schema data")?.to_vec();
            c.schemas.entry(id).or_insert(SchemaRec {
                name,
                encoding,
                data,
            });
        }
        op::CHANNEL => {
            let id = f.u16("channel id")?;
            let schema_id = f.u16("schema id")?;
            let topic = f.string("topic")?;
            let encoding = f.string("message encoding")?;
            let metadata = f.string_map("channel metadata")?;
            c.channels.entry(id).or_insert(ChannelRec {
                topic,
                schema_id,
                encoding,
                metadata,
            });
        }
        op::MESSAGE if !in_summary => c.messages.push(MessageRec {
            channel: f.u16("channel id")?,
            sequence: f.u32("sequence")?,
            log_time: f.u64("log time")?,
            publish_time: f.u64("publish time")?,
            data: f.rest().to_vec(),
        }),
        op::ATTACHMENT if !in_summary => {
            let log_time = f.u64("log time")?;
            let create_time = f.u64("create time")?;
            let name = f.string("attachment name")?;
            let media_type = f.string("media type")?;
            let data = f.bytes_u64("attachment data")?.to_vec();
            c.attachments.push(AttachmentRec {
                name,
                media_type,
                log_time,
                create_time,
                data,
            });
        }
        op::METADATA if !in_summary => {
            let name = f.string("metadata name")?;
            let m = f.string_map("metadata")?;
            c.metadata.push((name, m));
        }
        _ => {}
    }
    Ok(())
}
