//! Reading a recording, complete or cut short: every record up to the first that is
//! damaged or missing, chunks decompressed. [`Stream`] yields the records one at a
//! time (a chunk decompressed when it is reached), so `mcap info`, `mcap recover` and
//! `replay` read an hour-long recording in bounded memory; [`read_file`] collects a
//! small file whole.

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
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

/// Error of reading a file: [`Stream::open`], [`read_file`], [`scan_file`].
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

/// Reads every record of an MCAP file that can be read, messages into memory: for
/// small files and tests; a long recording is read with [`Stream`].
pub fn read_file(path: &Path) -> Result<Contents, ReadError> {
    let mut st = Stream::open(path)?;
    let c = collect(&mut st);
    io_result(&mut st, path)?;
    Ok(c)
}

/// Every item of `st`, into memory.
fn collect<R: Read>(st: &mut Stream<R>) -> Contents {
    let mut c = Contents::default();
    for it in st.by_ref() {
        c.add(it);
    }
    c.finish(st);
    c
}

/// `Err` when an I/O error (not damage) stopped `st`, which read `path`.
pub fn io_result<R: Read>(st: &mut Stream<R>, path: &Path) -> Result<(), ReadError> {
    match st.take_io_error() {
        Some(e) => Err(ReadError::Io {
            path: path.display().to_string(),
            source: e,
        }),
        None => Ok(()),
    }
}

/// As [`read_file`] without the messages: the header, schemas, channels,
/// attachments and metadata, the messages' count and log times per channel, and
/// whether the file is complete, in one pass of bounded memory (one chunk at a time).
pub fn scan_file(path: &Path) -> Result<(Contents, Counts), ReadError> {
    let mut st = Stream::open(path)?;
    let mut c = Contents::default();
    let mut n = Counts::default();
    for it in st.by_ref() {
        match it {
            Item::Message(m) => n.add(&m),
            it => c.add(it),
        }
    }
    c.finish(&st);
    io_result(&mut st, path)?;
    Ok((c, n))
}

/// Messages per channel, as [`scan_file`] counts them.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    /// Per channel: messages, their bytes.
    pub per_channel: BTreeMap<u16, (u64, u64)>,
    /// Messages in all.
    pub messages: u64,
    /// Least and greatest log time (ns), `None` without messages.
    pub log_times: Option<(u64, u64)>,
}

impl Counts {
    fn add(&mut self, m: &MessageRec) {
        let e = self.per_channel.entry(m.channel).or_default();
        e.0 += 1;
        e.1 += m.data.len() as u64;
        self.messages += 1;
        let (a, b) = self.log_times.unwrap_or((m.log_time, m.log_time));
        self.log_times = Some((a.min(m.log_time), b.max(m.log_time)));
    }
    /// The messages on channel `id`.
    pub fn on(&self, id: u16) -> u64 {
        self.per_channel.get(&id).map_or(0, |e| e.0)
    }
}

impl Contents {
    fn add(&mut self, it: Item) {
        match it {
            Item::Header { profile, library } => {
                self.profile = profile;
                self.library = library;
            }
            Item::Schema(id, s) => {
                self.schemas.insert(id, s);
            }
            Item::Channel(id, ch) => {
                self.channels.insert(id, ch);
            }
            Item::Message(m) => self.messages.push(m),
            Item::Attachment(a) => self.attachments.push(a),
            Item::Metadata(name, m) => self.metadata.push((name, m)),
        }
    }
    fn finish<R: Read>(&mut self, st: &Stream<R>) {
        self.complete = st.complete();
        self.stopped = st.stopped().map(str::to_string);
    }
}

/// One record of a file, as [`Stream`] yields them.
#[derive(Debug, Clone)]
pub enum Item {
    /// The header.
    Header {
        /// Profile (`ros2`).
        profile: String,
        /// Library that wrote it.
        library: String,
    },
    /// A schema, the first time its id is met.
    Schema(u16, SchemaRec),
    /// A channel, the first time its id is met.
    Channel(u16, ChannelRec),
    /// A message (data section only).
    Message(MessageRec),
    /// An attachment (data section only).
    Attachment(AttachmentRec),
    /// A metadata record, name and map (data section only).
    Metadata(String, BTreeMap<String, String>),
}

/// The records of an MCAP file in file order, read one at a time with a chunk
/// decompressed when it is reached: memory bounded by the largest record or chunk,
/// not by the file. It stops at the first damaged record, with [`Stream::stopped`]
/// saying which and why; what came before was yielded. Schema and channel records
/// repeat in a file (in chunks, in the summary): each id is yielded once, the first.
///
/// The records are read by Palpate itself, not by the `mcap` crate's reader, which
/// trusts lengths inside chunks (a 115-byte file could make it panic, abort or take
/// 3 GB): every length is checked against what remains of the file or the chunk
/// before anything is allocated, and a chunk is decompressed only up to its declared
/// size and [`MAX_CHUNK_BYTES`].
pub struct Stream<R> {
    src: R,
    /// File offset of the next record.
    pos: u64,
    /// File length.
    len: u64,
    /// The chunk being read: its records, the position in them, its file offset.
    chunk: Option<(Vec<u8>, usize, u64)>,
    in_summary: bool,
    done: bool,
    ends_with_magic: bool,
    stopped: Option<String>,
    schemas: std::collections::BTreeSet<u16>,
    channels: std::collections::BTreeSet<u16>,
    io_error: Option<std::io::Error>,
}

impl Stream<std::io::BufReader<std::fs::File>> {
    /// Opens `path`; `Err` when it cannot be read or does not start as MCAP.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let pstr = path.display().to_string();
        let io = |e| ReadError::Io {
            path: pstr.clone(),
            source: e,
        };
        let mut f = std::fs::File::open(path).map_err(io)?;
        let len = f.metadata().map_err(io)?.len();
        let mut tail = [0u8; 8];
        let ends = len >= 16
            && f.seek(SeekFrom::End(-8)).is_ok()
            && f.read_exact(&mut tail).is_ok()
            && tail == mcap::MAGIC;
        f.seek(SeekFrom::Start(0)).map_err(io)?;
        Stream::new(std::io::BufReader::with_capacity(1 << 20, f), len, ends)
            .map_err(|msg| ReadError::NotMcap { path: pstr, msg })
    }
}

impl<'a> Stream<std::io::Cursor<&'a [u8]>> {
    /// Reads from memory.
    pub fn from_bytes(buf: &'a [u8]) -> Result<Self, String> {
        let ends = buf.len() >= 16 && &buf[buf.len() - 8..] == mcap::MAGIC;
        Stream::new(std::io::Cursor::new(buf), buf.len() as u64, ends)
    }
}

impl<R: Read> Stream<R> {
    fn new(mut src: R, len: u64, ends_with_magic: bool) -> Result<Self, String> {
        let mut magic = [0u8; 8];
        if len < 8 || src.read_exact(&mut magic).is_err() || magic != mcap::MAGIC {
            return Err("it does not start with the MCAP magic".into());
        }
        Ok(Stream {
            src,
            pos: 8,
            len,
            chunk: None,
            in_summary: false,
            done: false,
            ends_with_magic,
            stopped: None,
            schemas: Default::default(),
            channels: Default::default(),
            io_error: None,
        })
    }

    /// Whether the file ends with a footer and the end magic, and nothing in it was
    /// found damaged (so far: final once the stream has ended).
    pub fn complete(&self) -> bool {
        self.ends_with_magic && self.stopped.is_none()
    }

    /// Why reading stopped before the end, for a damaged or truncated file.
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    fn stop(&mut self, msg: String) -> Option<Item> {
        self.stopped = Some(msg);
        self.done = true;
        self.chunk = None;
        None
    }

    /// The next record of the file itself (not inside a chunk): opcode, body, offset.
    fn next_outer(&mut self) -> Result<Option<(u8, Vec<u8>, u64)>, String> {
        let pos = self.pos;
        let left = self.len - pos;
        if left == 0 {
            return Ok(None);
        }
        let mut head = [0u8; 9];
        if left < 9 {
            let mut rest = [0u8; 8];
            if left == 8 {
                self.read_exact_or(&mut rest, || format!("the end at byte {pos}"))?;
                if rest == mcap::MAGIC {
                    return Ok(None); // the end magic after the footer
                }
            }
            return Err(format!(
                "the data ends inside a record header at byte {pos} ({left} bytes left)"
            ));
        }
        self.read_exact_or(&mut head, || format!("record at byte {pos}"))?;
        let opcode = head[0];
        let n = u64::from_le_bytes(head[1..9].try_into().unwrap());
        if n > left - 9 {
            return Err(format!(
                "record at byte {pos} (opcode 0x{opcode:02x}) declares {n} bytes, only {} follow",
                left - 9
            ));
        }
        if opcode == op::CHUNK && n > MAX_CHUNK_RECORD_BYTES {
            return Err(format!(
                "chunk at byte {pos} declares {n} bytes, more than a chunk of at most {MAX_CHUNK_BYTES} bytes decompressed can hold (record::read::MAX_CHUNK_BYTES)"
            ));
        }
        // Read as the bytes come, nothing reserved from the length: a file shorter
        // than it says (cut while being read) costs only what it holds.
        let mut body = Vec::new();
        if let Err(e) = (&mut self.src).take(n).read_to_end(&mut body) {
            return Err(self.io_fail(e, format!("record at byte {pos} (opcode 0x{opcode:02x})")));
        }
        if (body.len() as u64) < n {
            return Err(format!(
                "record at byte {pos} (opcode 0x{opcode:02x}): the file ends after {} of its {n} bytes",
                body.len()
            ));
        }
        self.pos += 9 + n;
        Ok(Some((opcode, body, pos)))
    }

    /// Reads exactly `buf.len()` bytes; the error names `what`.
    fn read_exact_or(
        &mut self,
        buf: &mut [u8],
        what: impl FnOnce() -> String,
    ) -> Result<(), String> {
        match self.src.read_exact(buf) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.io_fail(e, what())),
        }
    }

    /// The message of a read error; one other than the file ending early is kept
    /// apart ([`Stream::take_io_error`]): the file could not be read, which is not
    /// damage in it.
    fn io_fail(&mut self, e: std::io::Error, what: String) -> String {
        let msg = format!("{what}: {e}");
        if e.kind() != std::io::ErrorKind::UnexpectedEof {
            self.io_error = Some(e);
        }
        msg
    }

    /// The I/O error that stopped the stream, if one did (not damage: the file
    /// could not be read).
    pub fn take_io_error(&mut self) -> Option<std::io::Error> {
        self.io_error.take()
    }

    /// Turns one record (not a chunk) into an item; `Ok(None)` for one that yields
    /// nothing (an index, statistics, a repeated schema or channel, the summary's).
    fn item(&mut self, opcode: u8, body: &[u8]) -> Result<Option<Item>, String> {
        let mut f = Fields::new(body);
        let in_summary = self.in_summary;
        Ok(match opcode {
            op::HEADER => Some(Item::Header {
                profile: f.string("profile")?,
                library: f.string("library")?,
            }),
            op::SCHEMA => {
                let id = f.u16("schema id")?;
                let name = f.string("schema name")?;
                let encoding = f.string("schema encoding")?;
                let data = f.bytes_u32("schema data")?.to_vec();
                self.schemas.insert(id).then_some(Item::Schema(
                    id,
                    SchemaRec {
                        name,
                        encoding,
                        data,
                    },
                ))
            }
            op::CHANNEL => {
                let id = f.u16("channel id")?;
                let schema_id = f.u16("schema id")?;
                let topic = f.string("topic")?;
                let encoding = f.string("message encoding")?;
                let metadata = f.string_map("channel metadata")?;
                self.channels.insert(id).then_some(Item::Channel(
                    id,
                    ChannelRec {
                        topic,
                        schema_id,
                        encoding,
                        metadata,
                    },
                ))
            }
            op::MESSAGE if !in_summary => Some(Item::Message(MessageRec {
                channel: f.u16("channel id")?,
                sequence: f.u32("sequence")?,
                log_time: f.u64("log time")?,
                publish_time: f.u64("publish time")?,
                data: f.rest().to_vec(),
            })),
            op::ATTACHMENT if !in_summary => {
                let log_time = f.u64("log time")?;
                let create_time = f.u64("create time")?;
                let name = f.string("attachment name")?;
                let media_type = f.string("media type")?;
                let data = f.bytes_u64("attachment data")?.to_vec();
                Some(Item::Attachment(AttachmentRec {
                    name,
                    media_type,
                    log_time,
                    create_time,
                    data,
                }))
            }
            op::METADATA if !in_summary => {
                let name = f.string("metadata name")?;
                let m = f.string_map("metadata")?;
                Some(Item::Metadata(name, m))
            }
            _ => None,
        })
    }
}

impl<R: Read> Iterator for Stream<R> {
    type Item = Item;

    fn next(&mut self) -> Option<Item> {
        loop {
            if self.done {
                return None;
            }
            // Inside a chunk: its next record.
            if let Some((data, pos, at)) = self.chunk.take() {
                match next_record(&data, pos) {
                    None => continue,
                    Some(Err(e)) => return self.stop(format!("chunk at byte {at}: {e}")),
                    Some(Ok((op, range, next))) => {
                        let r = self.item(op, &data[range]);
                        self.chunk = Some((data, next, at));
                        match r {
                            Ok(Some(it)) => return Some(it),
                            Ok(None) => continue,
                            Err(e) => {
                                return self.stop(format!(
                                "chunk at byte {at}: record at byte {pos} (opcode 0x{op:02x}): {e}"
                            ))
                            }
                        }
                    }
                }
            }
            let (opcode, body, at) = match self.next_outer() {
                Ok(Some(r)) => r,
                Ok(None) => {
                    self.done = true;
                    return None;
                }
                Err(e) => return self.stop(e),
            };
            match opcode {
                op::FOOTER => {
                    self.done = true;
                    return None;
                }
                op::CHUNK => match chunk_records(&body) {
                    Ok(d) => self.chunk = Some((d, 0, at)),
                    Err(e) => return self.stop(format!("chunk at byte {at}: {e}")),
                },
                op::DATA_END => self.in_summary = true,
                _ => match self.item(opcode, &body) {
                    Ok(Some(it)) => return Some(it),
                    Ok(None) => {}
                    Err(e) => {
                        return self
                            .stop(format!("record at byte {at} (opcode 0x{opcode:02x}): {e}"))
                    }
                },
            }
        }
    }
}

/// The most bytes one chunk may decompress to. Palpate's writer closes a chunk every
/// 100 ms (well under 1 MiB), `ros2 bag` at 4 MiB; a chunk that claims more is
/// damaged or hostile and is not decompressed.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// The most bytes a Chunk record may hold: [`MAX_CHUNK_BYTES`] compressed by zstd or
/// lz4 at their worst (a little more than the input, under 1/128 of it), and its
/// header. A longer one is refused before its bytes are read.
const MAX_CHUNK_RECORD_BYTES: u64 = MAX_CHUNK_BYTES + MAX_CHUNK_BYTES / 128 + 4096;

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

/// The record of a chunk's `data` at `pos`: `(opcode, body range, next position)`;
/// a length that runs past the end is an error naming the record.
#[allow(clippy::type_complexity)]
fn next_record(
    data: &[u8],
    pos: usize,
) -> Option<Result<(u8, std::ops::Range<usize>, usize), String>> {
    if pos >= data.len() {
        return None;
    }
    let left = data.len() - pos;
    if left < 9 {
        return Some(Err(format!(
            "the data ends inside a record header at byte {pos} ({left} bytes left)"
        )));
    }
    let opcode = data[pos];
    let len = u64::from_le_bytes(data[pos + 1..pos + 9].try_into().unwrap());
    if len > (left - 9) as u64 {
        return Some(Err(format!(
            "record at byte {pos} (opcode 0x{opcode:02x}) declares {len} bytes, only {} follow",
            left - 9
        )));
    }
    let body = pos + 9..pos + 9 + len as usize;
    let next = body.end;
    Some(Ok((opcode, body, next)))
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
pub fn read_bytes(buf: &[u8]) -> Result<Contents, String> {
    Ok(collect(&mut Stream::from_bytes(buf)?))
}
