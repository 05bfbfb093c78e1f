//! The one reader of recordings and track files: a stream of typed entries in file order,
//! in memory bounded by the largest chunk (about a second of data), however long the file.
//!
//! Every record is checked before the `mcap` crate parses it ([`crate::mcap_check`]), so a
//! damaged length reads as the end of the file, never as an allocation of what it claims.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use prost::Message as _;

use super::{
    BodiesFrame, CentresFrame, Log, PointsFrame, RecordStatus, StreamInfo, TOPIC_BODIES, TOPIC_CAMERAS, TOPIC_CENTRES,
    TOPIC_MARKERSET, TOPIC_POINTS, TOPIC_STATUS, TOPIC_STREAM, proto,
};

use super::format::{MAGIC as MCAP_MAGIC, OP_CHANNEL, OP_CHUNK, OP_FOOTER, OP_MESSAGE};

/// One message of a log that a command uses, decoded.
#[derive(Clone, Debug)]
pub enum Entry {
    Stream(StreamInfo),
    Centres(CentresFrame),
    Status(RecordStatus),
    Points(PointsFrame),
    Bodies(BodiesFrame),
    Markerset(primas_recon::MarkerSet),
    Cameras(Vec<primas_calib::Camera>),
}

/// Reads a log entry by entry ([`LogReader::next_entry`]). Messages on other topics are
/// counted in [`LogReader::topics`] and skipped.
pub struct LogReader<R> {
    input: R,
    path: PathBuf,
    /// No record may be longer than the file.
    length: u64,
    /// Bytes consumed so far (for progress).
    offset: u64,
    body: Vec<u8>,
    /// The current chunk's records, decompressed, and how far they are read.
    chunk: Vec<u8>,
    chunk_at: usize,
    largest_chunk: usize,
    /// Each channel's topic, and whether its messages are protobuf (else JSON).
    topics_by_channel: HashMap<u16, (String, bool)>,
    messages: u64,
    done: bool,
    /// Messages per topic, so far.
    pub topics: BTreeMap<String, u64>,
    /// Why reading stopped early, when the file is truncated or damaged.
    pub truncated: Option<String>,
}

impl<R> std::fmt::Debug for LogReader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogReader").field("path", &self.path).field("offset", &self.offset).finish_non_exhaustive()
    }
}

impl LogReader<BufReader<File>> {
    /// Opens a log file.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).with_context(|| format!("reading {}", path.display()))?;
        let length = file.metadata().with_context(|| format!("reading {}", path.display()))?.len();
        LogReader::new(BufReader::with_capacity(1 << 16, file), length, path)
    }
}

impl<R: Read> LogReader<R> {
    /// A reader of `length` bytes from `input`; `path` names it in errors.
    pub fn new(mut input: R, length: u64, path: &Path) -> Result<Self> {
        let mut magic = [0u8; 8];
        let got = read_up_to(&mut input, &mut magic).with_context(|| format!("reading {}", path.display()))?;
        if got < magic.len() || magic != MCAP_MAGIC {
            bail!("{} is not an MCAP file (it does not start with the MCAP magic bytes)", path.display());
        }
        Ok(LogReader {
            input,
            path: path.to_path_buf(),
            length,
            offset: 8,
            body: Vec::new(),
            chunk: Vec::new(),
            chunk_at: 0,
            largest_chunk: 0,
            topics_by_channel: HashMap::new(),
            messages: 0,
            done: false,
            topics: BTreeMap::new(),
            truncated: None,
        })
    }

    /// How the messages of `topic` are encoded (`"json"` or `"protobuf"`), once its channel
    /// has been read.
    pub fn message_encoding(&self, topic: &str) -> Option<&'static str> {
        self.topics_by_channel
            .values()
            .find(|(t, _)| t == topic)
            .map(|&(_, protobuf)| if protobuf { "protobuf" } else { "json" })
    }

    /// Bytes of the file read so far.
    pub fn position(&self) -> u64 {
        self.offset
    }

    fn stop(&mut self, why: String) {
        if self.truncated.is_none() {
            self.truncated = Some(why);
        }
        self.done = true;
    }

    /// The next message on a topic the commands use; `None` at the end of the file or of
    /// its sound part ([`LogReader::truncated`] says which). A message that does not
    /// decode is an error naming it.
    pub fn next_entry(&mut self) -> Result<Option<Entry>> {
        while let Some((topic, protobuf, data)) = self.next_message()? {
            let index = self.messages - 1;
            let path = &self.path;
            let bad = |e: serde_json::Error| anyhow!("{}: message {index} on {topic}: {e}", path.display());
            let text = || std::str::from_utf8(&data).map_err(|e| anyhow!("{}: {topic}: {e}", path.display()));
            let entry = match topic.as_str() {
                TOPIC_STREAM => Entry::Stream(serde_json::from_slice(&data).map_err(bad)?),
                TOPIC_CENTRES if protobuf => Entry::Centres(
                    proto::CentresFrameProto::decode(data.as_slice())
                        .map_err(|e| e.to_string())
                        .and_then(|m| m.to_frame())
                        .map_err(|e| anyhow!("{}: message {index} on {topic}: {e}", path.display()))?,
                ),
                TOPIC_CENTRES => Entry::Centres(serde_json::from_slice(&data).map_err(bad)?),
                TOPIC_STATUS => Entry::Status(serde_json::from_slice(&data).map_err(bad)?),
                TOPIC_POINTS if protobuf => Entry::Points(
                    proto::PointsFrameProto::decode(data.as_slice())
                        .map_err(|e| e.to_string())
                        .and_then(|m| m.to_frame())
                        .map_err(|e| anyhow!("{}: message {index} on {topic}: {e}", path.display()))?,
                ),
                TOPIC_POINTS => Entry::Points(serde_json::from_slice(&data).map_err(bad)?),
                TOPIC_BODIES => Entry::Bodies(serde_json::from_slice(&data).map_err(bad)?),
                TOPIC_MARKERSET => Entry::Markerset(primas_recon::MarkerSet::from_json(text()?, path)?),
                TOPIC_CAMERAS => Entry::Cameras(primas_calib::file::cameras_from_json(text()?, path)?),
                _ => continue,
            };
            return Ok(Some(entry));
        }
        Ok(None)
    }

    /// The next message's topic and bytes, whatever its topic.
    fn next_message(&mut self) -> Result<Option<(String, bool, Vec<u8>)>> {
        loop {
            // Records of the current chunk first.
            if self.chunk_at < self.chunk.len() {
                let records = std::mem::take(&mut self.chunk);
                let at = self.chunk_at;
                let next = chunk_record(&records, at);
                let found = if let Some((opcode, body, end)) = next {
                    self.chunk_at = end;
                    self.record(opcode, body)
                } else {
                    self.chunk_at = records.len();
                    Err(format!("a damaged chunk record at byte {at} of a chunk"))
                };
                self.chunk = records;
                match found {
                    Ok(Some(m)) => return Ok(Some(m)),
                    Ok(None) => continue,
                    Err(why) => {
                        self.stop(why);
                        return Ok(None);
                    }
                }
            }
            if self.done {
                return Ok(None);
            }
            let start = self.offset;
            let mut head = [0u8; 9];
            let got =
                read_up_to(&mut self.input, &mut head).with_context(|| format!("reading {}", self.path.display()))?;
            if got == 0 {
                // A file that ends between records: a writer that was stopped before its footer.
                self.stop(format!("the file ends at byte {start} without a footer"));
                return Ok(None);
            }
            if got < head.len() {
                self.stop(format!("the file ends inside a record at byte {start}"));
                return Ok(None);
            }
            self.offset += 9;
            let opcode = head[0];
            let len = u64::from_le_bytes(head[1..].try_into().unwrap_or_default());
            if len > self.length {
                self.stop(format!("a damaged record at byte {start}: read up to it"));
                return Ok(None);
            }
            let mut body = std::mem::take(&mut self.body);
            body.resize(usize::try_from(len).unwrap_or(usize::MAX), 0);
            let got =
                read_up_to(&mut self.input, &mut body).with_context(|| format!("reading {}", self.path.display()))?;
            self.offset += got as u64;
            if got < body.len() {
                self.body = body;
                self.stop(format!("the file ends inside a record at byte {start}"));
                return Ok(None);
            }
            let mut records = std::mem::take(&mut self.chunk);
            let sound = crate::mcap_check::record_ok(opcode, &body, &mut self.largest_chunk, Some(&mut records));
            let found = if !sound {
                Err(format!("a damaged record at byte {start}: read up to it"))
            } else if opcode == OP_CHUNK {
                self.chunk_at = 0;
                chunk_contents(&body, &mut records)
                    .map(|()| None)
                    .map_err(|e| format!("reading stopped after {} messages: {e}", self.messages))
            } else if opcode == OP_FOOTER {
                self.done = true;
                Ok(None)
            } else {
                self.record(opcode, &body)
            };
            self.chunk = records;
            self.body = body;
            match found {
                Ok(Some(m)) => return Ok(Some(m)),
                Ok(None) => {}
                Err(why) => {
                    self.stop(why);
                    return Ok(None);
                }
            }
        }
    }

    /// A checked record outside a chunk's decompression: a channel is remembered, a
    /// message returned with its topic.
    fn record(&mut self, opcode: u8, body: &[u8]) -> std::result::Result<Option<(String, bool, Vec<u8>)>, String> {
        if opcode != OP_CHANNEL && opcode != OP_MESSAGE {
            return Ok(None);
        }
        let stopped = |e: &dyn std::fmt::Display, n: u64| format!("reading stopped after {n} messages: {e}");
        match mcap::parse_record(opcode, body) {
            Ok(mcap::records::Record::Channel(c)) => {
                self.topics_by_channel.insert(c.id, (c.topic, c.message_encoding == "protobuf"));
                Ok(None)
            }
            Ok(mcap::records::Record::Message { header, data }) => {
                let Some((topic, protobuf)) = self.topics_by_channel.get(&header.channel_id) else {
                    return Err(stopped(&format!("a message on unknown channel {}", header.channel_id), self.messages));
                };
                self.messages += 1;
                *self.topics.entry(topic.clone()).or_insert(0) += 1;
                Ok(Some((topic.clone(), *protobuf, data.into_owned())))
            }
            Ok(_) => Ok(None),
            Err(e) => Err(stopped(&e, self.messages)),
        }
    }
}

/// The record at `at` of a chunk's records: opcode, body and where the next one starts.
fn chunk_record(records: &[u8], at: usize) -> Option<(u8, &[u8], usize)> {
    let opcode = *records.get(at)?;
    let len = usize::try_from(u64::from_le_bytes(records.get(at + 1..at + 9)?.try_into().ok()?)).ok()?;
    let end = (at + 9).checked_add(len)?;
    Some((opcode, records.get(at + 9..end)?, end))
}

/// A chunk's records: as [`crate::mcap_check::record_ok`] decompressed them (zstd, none),
/// else (lz4) by the `mcap` crate's own chunk reader, re-encoded as records.
fn chunk_contents(body: &[u8], records: &mut Vec<u8>) -> std::result::Result<(), String> {
    let Ok(mcap::records::Record::Chunk { header, data }) = mcap::parse_record(OP_CHUNK, body) else {
        return Err("a chunk that does not parse".into());
    };
    if header.compression.is_empty() || header.compression == "zstd" {
        return Ok(());
    }
    records.clear();
    for record in mcap::read::ChunkReader::new(header, &data).map_err(|e| e.to_string())? {
        let record = record.map_err(|e| e.to_string())?;
        let (opcode, bytes): (u8, Vec<u8>) = match record {
            mcap::records::Record::Channel(c) => {
                let mut b = Vec::new();
                b.extend_from_slice(&c.id.to_le_bytes());
                b.extend_from_slice(&c.schema_id.to_le_bytes());
                for s in [&c.topic, &c.message_encoding] {
                    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
                    b.extend_from_slice(s.as_bytes());
                }
                b.extend_from_slice(&0u32.to_le_bytes());
                (OP_CHANNEL, b)
            }
            mcap::records::Record::Message { header, data } => {
                let mut b = Vec::with_capacity(22 + data.len());
                b.extend_from_slice(&header.channel_id.to_le_bytes());
                b.extend_from_slice(&header.sequence.to_le_bytes());
                b.extend_from_slice(&header.log_time.to_le_bytes());
                b.extend_from_slice(&header.publish_time.to_le_bytes());
                b.extend_from_slice(&data);
                (OP_MESSAGE, b)
            }
            _ => continue,
        };
        records.push(opcode);
        records.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
        records.extend_from_slice(&bytes);
    }
    Ok(())
}

/// Reads until `buf` is full or the input ends; the bytes read.
fn read_up_to(input: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match input.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Reads a whole log written by [`super::LogWriter`] (or any MCAP file with these topics)
/// into memory. A truncated file is read up to its last whole chunk and `truncated` says
/// so. Long recordings are better walked with [`LogReader`].
pub fn read_log(path: &Path) -> Result<Log> {
    collect(LogReader::open(path)?)
}

/// [`read_log`] on a file's bytes already read; `path` names it in errors.
pub fn read_log_bytes(path: &Path, bytes: &[u8]) -> Result<Log> {
    collect(LogReader::new(bytes, bytes.len() as u64, path)?)
}

fn collect<R: Read>(mut reader: LogReader<R>) -> Result<Log> {
    let mut log = Log { path: reader.path.clone(), ..Log::default() };
    while let Some(entry) = reader.next_entry()? {
        log.add(entry);
    }
    log.topics = std::mem::take(&mut reader.topics);
    log.truncated = reader.truncated.take();
    Ok(log)
}

impl Log {
    /// Adds one entry as [`read_log`] does: the last description, status, cameras and
    /// marker set count; frames, points and bodies are kept in order.
    pub fn add(&mut self, entry: Entry) {
        match entry {
            Entry::Stream(s) => self.stream = Some(s),
            Entry::Centres(f) => self.frames.push(f),
            Entry::Status(s) => self.status = Some(s),
            Entry::Points(p) => self.points.push(p),
            Entry::Bodies(b) => self.bodies.push(b),
            Entry::Markerset(m) => self.markerset = Some(m),
            Entry::Cameras(c) => self.cameras = Some(c),
        }
    }
}
