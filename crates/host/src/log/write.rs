//! The one writer of MCAP files: zstd chunks with message indexes, then a summary of
//! schemas, channels, statistics and chunk and metadata indexes (the layout the `mcap`
//! crate and Foxglove write and read), in memory bounded however long the recording.
//!
//! Why not the `mcap` crate's writer: it keeps every chunk's index in memory for the
//! summary (about 260 bytes a chunk, a megabyte an hour at one chunk a second, with no
//! option to bound it), so an hours-long recording grows without bound. Here the chunk
//! indexes go to an unnamed file beside the output as the chunks are written, and are
//! copied into the summary at the end. The reader side stays the crate's (and our checked
//! reader, [`super::read`]); the tests read every file we write with both.
//!
//! Chunks are compressed and written on a thread of their own, as the recorder's other
//! thread reads the link: two chunks at most are in flight, their buffers reused.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use super::format::{
    MAGIC, OP_CHANNEL, OP_CHUNK, OP_CHUNK_INDEX, OP_DATA_END, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_MESSAGE_INDEX,
    OP_METADATA, OP_METADATA_INDEX, OP_SCHEMA, OP_STATISTICS, OP_SUMMARY_OFFSET,
};

/// A chunk is closed once its records reach this many bytes, uncompressed (the `mcap`
/// crate's default: about a second of a 6-camera recording).
pub const CHUNK_SIZE: usize = 1 << 20;

/// Chunk buffers in all: the open one, one waiting and one being written. A fixed pool,
/// not allocated and freed chunk by chunk: glibc would keep the freed megabytes of the
/// heap as the process's own, in steps, as the buffers happened to fall.
const CHUNK_POOL: usize = 3;

/// zstd's default level (3): the `mcap` crate's default too.
const ZSTD_LEVEL: i32 = 0;

/// Appends records to a byte buffer: the opcode, the body's length and the body.
struct Record<'a> {
    out: &'a mut Vec<u8>,
    length_at: usize,
}

impl<'a> Record<'a> {
    fn start(out: &'a mut Vec<u8>, opcode: u8) -> Self {
        out.push(opcode);
        let length_at = out.len();
        out.extend_from_slice(&0u64.to_le_bytes());
        Record { out, length_at }
    }

    fn u8(&mut self, v: u8) -> &mut Self {
        self.out.push(v);
        self
    }

    fn u16(&mut self, v: u16) -> &mut Self {
        self.out.extend_from_slice(&v.to_le_bytes());
        self
    }

    fn u32(&mut self, v: u32) -> &mut Self {
        self.out.extend_from_slice(&v.to_le_bytes());
        self
    }

    fn u64(&mut self, v: u64) -> &mut Self {
        self.out.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A string or byte array with a u32 length prefix.
    fn bytes32(&mut self, v: &[u8]) -> &mut Self {
        self.u32(v.len() as u32);
        self.out.extend_from_slice(v);
        self
    }

    fn string(&mut self, v: &str) -> &mut Self {
        self.bytes32(v.as_bytes())
    }

    fn raw(&mut self, v: &[u8]) -> &mut Self {
        self.out.extend_from_slice(v);
        self
    }

    /// A map or array: a u32 byte length, then what `body` appends.
    fn prefixed32(&mut self, body: impl FnOnce(&mut Self)) -> &mut Self {
        let at = self.out.len();
        self.u32(0);
        body(self);
        let length = (self.out.len() - at - 4) as u32;
        self.out[at..at + 4].copy_from_slice(&length.to_le_bytes());
        self
    }

    fn string_map(&mut self, map: &BTreeMap<String, String>) -> &mut Self {
        self.prefixed32(|r| {
            for (k, v) in map {
                r.string(k).string(v);
            }
        })
    }

    /// Writes the body's length in; the record's total length.
    fn end(&mut self) -> u64 {
        let length = (self.out.len() - self.length_at - 8) as u64;
        self.out[self.length_at..self.length_at + 8].copy_from_slice(&length.to_le_bytes());
        length + 9
    }
}

/// The file, with its position and a running CRC-32 of what was written since `restart`.
struct CrcFile {
    file: BufWriter<File>,
    position: u64,
    crc: crc32fast::Hasher,
}

impl CrcFile {
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.file.write_all(bytes)?;
        self.crc.update(bytes);
        self.position += bytes.len() as u64;
        Ok(())
    }

    /// The CRC so far, and a new one from here.
    fn restart(&mut self) -> u32 {
        std::mem::take(&mut self.crc).finalize()
    }
}

/// One chunk's records on their way to the file, with each channel's message index
/// (log time, offset of the message in the records).
#[derive(Default)]
struct ChunkJob {
    records: Vec<u8>,
    start_time: u64,
    end_time: u64,
    indexes: BTreeMap<u16, Vec<(u64, u64)>>,
}

impl ChunkJob {
    /// A pooled buffer, its pages written once so that the recording's memory is taken
    /// when the writer starts, not the first time the file falls behind.
    fn with_capacity() -> Self {
        let mut records = vec![0u8; CHUNK_SIZE + (1 << 16)];
        records.fill(1);
        records.clear();
        ChunkJob { records, ..ChunkJob::default() }
    }

    fn clear(&mut self) {
        self.records.clear();
        self.start_time = u64::MAX;
        self.end_time = 0;
        for index in self.indexes.values_mut() {
            index.clear();
        }
    }

    fn has_messages(&self) -> bool {
        self.indexes.values().any(|i| !i.is_empty())
    }
}

enum Job {
    Chunk(ChunkJob),
    /// A record outside the chunks (metadata), with its index's name.
    Metadata(Vec<u8>, String),
    /// Flush the file to the operating system.
    Flush,
}

/// What the file thread hands back at the end.
struct Written {
    file: CrcFile,
    /// The chunk indexes, serialized, in file order (bounded memory: on disk).
    chunk_indexes: BufWriter<File>,
    chunk_count: u32,
    /// (offset, length, name) of each metadata record; a handful a file.
    metadata: Vec<(u64, u64, String)>,
}

/// The file thread: compresses each chunk, writes it with its message indexes, and its
/// chunk index to the side file.
fn write_jobs(mut written: Written, jobs: &Receiver<Job>, done: &SyncSender<ChunkJob>) -> io::Result<Written> {
    let mut compressor = zstd::bulk::Compressor::new(ZSTD_LEVEL)?;
    // Sized for the largest chunk from the start (zstd sizes its tables by the input), and
    // every page of its tables touched by bytes that hash everywhere (zeros would touch one
    // entry): the memory a recording needs is taken at once, not in steps as data comes.
    let largest = CHUNK_SIZE + (1 << 16);
    let mut compressed = vec![1u8; zstd::zstd_safe::compress_bound(largest)];
    compressed.clear();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let noise: Vec<u8> = (0..largest)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 32) as u8
        })
        .collect();
    compressor.compress_to_buffer(&noise, &mut compressed)?;
    drop(noise);
    compressed.clear();
    let mut record = Vec::new();
    for job in jobs {
        match job {
            Job::Chunk(chunk) => {
                compressed.clear();
                compressed.reserve(zstd::zstd_safe::compress_bound(chunk.records.len()));
                compressor.compress_to_buffer(&chunk.records, &mut compressed)?;
                let (start_time, end_time) =
                    if chunk.has_messages() { (chunk.start_time, chunk.end_time) } else { (0, 0) };
                let start = written.file.position;
                // The chunk header, then the compressed records streamed after it.
                record.clear();
                let mut r = Record::start(&mut record, OP_CHUNK);
                r.u64(start_time)
                    .u64(end_time)
                    .u64(chunk.records.len() as u64)
                    .u32(crc32fast::hash(&chunk.records))
                    .string("zstd")
                    .u64(compressed.len() as u64);
                // Its length (after the opcode) counts the compressed records too.
                let body = (record.len() - 9 + compressed.len()) as u64;
                record[1..9].copy_from_slice(&body.to_le_bytes());
                written.file.write(&record)?;
                written.file.write(&compressed)?;
                let chunk_length = written.file.position - start;
                let index_start = written.file.position;
                let mut index_offsets = Vec::new();
                for (&channel, entries) in &chunk.indexes {
                    if entries.is_empty() {
                        continue;
                    }
                    index_offsets.push((channel, written.file.position));
                    record.clear();
                    let mut r = Record::start(&mut record, OP_MESSAGE_INDEX);
                    r.u16(channel).prefixed32(|r| {
                        for &(time, offset) in entries {
                            r.u64(time).u64(offset);
                        }
                    });
                    r.end();
                    written.file.write(&record)?;
                }
                record.clear();
                let mut r = Record::start(&mut record, OP_CHUNK_INDEX);
                r.u64(start_time)
                    .u64(end_time)
                    .u64(start)
                    .u64(chunk_length)
                    .prefixed32(|r| {
                        for &(channel, offset) in &index_offsets {
                            r.u16(channel).u64(offset);
                        }
                    })
                    .u64(written.file.position - index_start)
                    .string("zstd")
                    .u64(compressed.len() as u64)
                    .u64(chunk.records.len() as u64);
                r.end();
                written.chunk_indexes.write_all(&record)?;
                written.chunk_count += 1;
                // Back for reuse (the channel holds the whole pool; the writer may be gone).
                let _ = done.try_send(chunk);
            }
            Job::Metadata(bytes, name) => {
                written.metadata.push((written.file.position, bytes.len() as u64, name));
                written.file.write(&bytes)?;
            }
            Job::Flush => written.file.file.flush()?,
        }
    }
    Ok(written)
}

/// Writes an MCAP file: schemas and channels added once, messages in zstd chunks.
pub struct McapWriter {
    chunk: ChunkJob,
    jobs: Option<SyncSender<Job>>,
    reused: Receiver<ChunkJob>,
    /// The pool's buffers not yet used (all of them are made at the start).
    spare: Vec<ChunkJob>,
    thread: Option<JoinHandle<io::Result<Written>>>,
    schemas: Vec<(u16, String, String, Vec<u8>)>,
    channels: Vec<(u16, u16, String, String)>,
    message_counts: BTreeMap<u16, u64>,
    start_time: u64,
    end_time: u64,
    finished: bool,
}

impl std::fmt::Debug for McapWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter").field("channels", &self.channels.len()).finish_non_exhaustive()
    }
}

impl McapWriter {
    /// Starts the file at `path` (created or replaced), its header naming `library`.
    pub fn create(path: &Path, library: &str) -> io::Result<Self> {
        let file = File::create(path)?;
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let chunk_indexes = BufWriter::new(tempfile::tempfile_in(dir)?);
        let mut file =
            CrcFile { file: BufWriter::with_capacity(1 << 16, file), position: 0, crc: crc32fast::Hasher::new() };
        let mut header = MAGIC.to_vec();
        Record::start(&mut header, OP_HEADER).string("").string(library).end();
        file.write(&header)?;
        let written = Written { file, chunk_indexes, chunk_count: 0, metadata: Vec::new() };
        let (jobs, incoming) = sync_channel(1);
        let (done, reused) = sync_channel(CHUNK_POOL);
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || write_jobs(written, &incoming, &done))?;
        let mut chunk = ChunkJob::with_capacity();
        chunk.clear();
        Ok(McapWriter {
            chunk,
            jobs: Some(jobs),
            reused,
            spare: (1..CHUNK_POOL).map(|_| ChunkJob::with_capacity()).collect(),
            thread: Some(thread),
            schemas: Vec::new(),
            channels: Vec::new(),
            message_counts: BTreeMap::new(),
            start_time: u64::MAX,
            end_time: 0,
            finished: false,
        })
    }

    /// Adds a schema; its id (from 1).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let id = u16::try_from(self.schemas.len() + 1).map_err(|_| io::Error::other("more than 65,535 schemas"))?;
        Record::start(&mut self.chunk.records, OP_SCHEMA).u16(id).string(name).string(encoding).bytes32(data).end();
        self.schemas.push((id, name.to_string(), encoding.to_string(), data.to_vec()));
        Ok(id)
    }

    /// Adds a channel on `topic` with schema `schema_id`; its id (from 0).
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, message_encoding: &str) -> io::Result<u16> {
        let id = u16::try_from(self.channels.len()).map_err(|_| io::Error::other("more than 65,536 channels"))?;
        Self::channel_record(&mut self.chunk.records, (id, schema_id, topic, message_encoding));
        self.channels.push((id, schema_id, topic.to_string(), message_encoding.to_string()));
        self.message_counts.insert(id, 0);
        Ok(id)
    }

    fn channel_record(out: &mut Vec<u8>, (id, schema_id, topic, encoding): (u16, u16, &str, &str)) {
        Record::start(out, OP_CHANNEL).u16(id).u16(schema_id).string(topic).string(encoding).u32(0).end();
    }

    /// Writes a message on channel `channel_id` (made by [`Self::add_channel`]).
    pub fn write_message(&mut self, channel_id: u16, sequence: u32, log_time: u64, data: &[u8]) -> io::Result<()> {
        // A message that would take the chunk past its size starts the next one, so that the
        // pooled buffers keep their size (only a message larger than a chunk grows one).
        if self.chunk.records.len() + 31 + data.len() > CHUNK_SIZE {
            self.close_chunk()?;
        }
        let offset = self.chunk.records.len() as u64;
        Record::start(&mut self.chunk.records, OP_MESSAGE)
            .u16(channel_id)
            .u32(sequence)
            .u64(log_time)
            .u64(log_time)
            .raw(data)
            .end();
        self.chunk.indexes.entry(channel_id).or_default().push((log_time, offset));
        self.chunk.start_time = self.chunk.start_time.min(log_time);
        self.chunk.end_time = self.chunk.end_time.max(log_time);
        *self.message_counts.entry(channel_id).or_insert(0) += 1;
        self.start_time = self.start_time.min(log_time);
        self.end_time = self.end_time.max(log_time);
        if self.chunk.records.len() >= CHUNK_SIZE { self.close_chunk() } else { Ok(()) }
    }

    /// Writes a metadata record (outside the chunks, as MCAP wants).
    pub fn write_metadata(&mut self, name: &str, values: &BTreeMap<String, String>) -> io::Result<()> {
        self.close_chunk()?;
        let mut bytes = Vec::new();
        Record::start(&mut bytes, OP_METADATA).string(name).string_map(values).end();
        self.send(Job::Metadata(bytes, name.to_string()))
    }

    /// Closes the open chunk (if it holds anything) and hands it to the file thread.
    fn close_chunk(&mut self) -> io::Result<()> {
        if self.chunk.records.is_empty() {
            return Ok(());
        }
        let mut next = if let Some(free) = self.spare.pop() {
            free
        } else if let Ok(free) = self.reused.recv() {
            free
        } else {
            return Err(self.stop_thread().err().unwrap_or_else(|| io::Error::other("the MCAP file's writer stopped")));
        };
        next.clear();
        let chunk = std::mem::replace(&mut self.chunk, next);
        self.send(Job::Chunk(chunk))
    }

    fn send(&mut self, job: Job) -> io::Result<()> {
        let sent = self.jobs.as_ref().is_some_and(|jobs| jobs.send(job).is_ok());
        if sent {
            Ok(())
        } else {
            Err(self.stop_thread().err().unwrap_or_else(|| io::Error::other("the MCAP file's writer stopped")))
        }
    }

    /// Ends the file thread; what it wrote, or its error.
    fn stop_thread(&mut self) -> io::Result<Written> {
        self.jobs = None;
        let thread = self.thread.take().ok_or_else(|| io::Error::other("the MCAP file's writer stopped earlier"))?;
        thread.join().map_err(|_| io::Error::other("the MCAP file's writer panicked"))?
    }

    /// Closes the chunk and passes everything written so far to the operating system, so
    /// that a recorder that dies loses at most what came after.
    pub fn flush(&mut self) -> io::Result<()> {
        self.close_chunk()?;
        self.send(Job::Flush)
    }

    /// Writes the summary (schemas, channels, statistics, chunk and metadata indexes, their
    /// offsets) and the footer, and closes the file.
    pub fn finish(&mut self) -> io::Result<()> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        self.close_chunk()?;
        let Written { mut file, chunk_indexes, chunk_count, metadata } = self.stop_thread()?;
        let mut out = Vec::new();
        let data_crc = file.restart();
        Record::start(&mut out, OP_DATA_END).u32(data_crc).end();
        file.write(&out)?;
        file.restart();
        let summary_start = file.position;
        let mut groups = Vec::new();
        out.clear();
        for (id, name, encoding, data) in &self.schemas {
            Record::start(&mut out, OP_SCHEMA).u16(*id).string(name).string(encoding).bytes32(data).end();
        }
        group(&mut groups, &mut file, OP_SCHEMA, &out)?;
        out.clear();
        for (id, schema_id, topic, encoding) in &self.channels {
            Self::channel_record(&mut out, (*id, *schema_id, topic, encoding));
        }
        group(&mut groups, &mut file, OP_CHANNEL, &out)?;
        out.clear();
        let (start, end) = if self.start_time == u64::MAX { (0, 0) } else { (self.start_time, self.end_time) };
        Record::start(&mut out, OP_STATISTICS)
            .u64(self.message_counts.values().sum())
            .u16(self.schemas.len() as u16)
            .u32(self.channels.len() as u32)
            .u32(0)
            .u32(metadata.len() as u32)
            .u32(chunk_count)
            .u64(start)
            .u64(end)
            .prefixed32(|r| {
                for (&id, &count) in &self.message_counts {
                    r.u16(id).u64(count);
                }
            })
            .end();
        group(&mut groups, &mut file, OP_STATISTICS, &out)?;
        // The chunk indexes, copied from the side file in pieces.
        let mut side = chunk_indexes.into_inner().map_err(io::IntoInnerError::into_error)?;
        let side_length = side.stream_position()?;
        if side_length > 0 {
            groups.push((OP_CHUNK_INDEX, file.position, side_length));
            side.seek(SeekFrom::Start(0))?;
            let mut piece = vec![0u8; 1 << 16];
            loop {
                let n = io::Read::read(&mut side, &mut piece)?;
                if n == 0 {
                    break;
                }
                file.write(&piece[..n])?;
            }
        }
        out.clear();
        for (offset, length, name) in &metadata {
            Record::start(&mut out, OP_METADATA_INDEX).u64(*offset).u64(*length).string(name).end();
        }
        group(&mut groups, &mut file, OP_METADATA_INDEX, &out)?;
        let summary_offset_start = file.position;
        out.clear();
        for &(opcode, start, length) in &groups {
            Record::start(&mut out, OP_SUMMARY_OFFSET).u8(opcode).u64(start).u64(length).end();
        }
        file.write(&out)?;
        out.clear();
        out.push(OP_FOOTER);
        out.extend_from_slice(&20u64.to_le_bytes());
        out.extend_from_slice(&summary_start.to_le_bytes());
        out.extend_from_slice(&summary_offset_start.to_le_bytes());
        file.write(&out)?;
        let summary_crc = file.restart();
        file.write(&summary_crc.to_le_bytes())?;
        file.write(MAGIC)?;
        file.file.flush()
    }
}

/// Writes one group of summary records, noting where it lies for the summary offsets.
fn group(groups: &mut Vec<(u8, u64, u64)>, file: &mut CrcFile, opcode: u8, bytes: &[u8]) -> io::Result<()> {
    if !bytes.is_empty() {
        groups.push((opcode, file.position, bytes.len() as u64));
        file.write(bytes)?;
    }
    Ok(())
}

impl Drop for McapWriter {
    /// A writer dropped unfinished (an error on the way) still ends its file properly.
    fn drop(&mut self) {
        if !self.finished {
            let _ = self.finish();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A message as the tests compare them: channel, sequence, log time, bytes.
    type Sent = (u16, u32, u64, Vec<u8>);

    /// A log of several chunks, a flush and a metadata record between messages, as bytes.
    fn sample(dir: &Path) -> (Vec<u8>, Vec<Sent>) {
        let path = dir.join("sample.mcap");
        let mut w = McapWriter::create(&path, "primas test").unwrap();
        let json = w.add_schema("primas.A", "jsonschema", b"{}").unwrap();
        let proto = w.add_schema("primas.B", "protobuf", b"\x0a\x00").unwrap();
        let channels = [w.add_channel(json, "/a", "json").unwrap(), w.add_channel(proto, "/b", "protobuf").unwrap()];
        let mut sent = Vec::new();
        for i in 0..6_000u32 {
            if i == 2_500 {
                w.write_metadata("primas.rig", &BTreeMap::from([("cameras".into(), "six".into())])).unwrap();
            }
            if i == 3_000 {
                w.flush().unwrap();
            }
            let channel = channels[(i % 3 == 0) as usize];
            // Half-random bytes, so that the chunks do not compress to nothing.
            let data: Vec<u8> =
                (0..600u32).map(|k| (k.wrapping_mul(2_654_435_761) ^ i.wrapping_mul(40_503)) as u8).collect();
            let time = 1_000_000 + u64::from(i) * 10_000_000;
            w.write_message(channel, i + 1, time, &data).unwrap();
            sent.push((channel, i + 1, time, data));
        }
        // A channel added late, with no messages.
        w.add_channel(json, "/c", "json").unwrap();
        w.finish().unwrap();
        (std::fs::read(&path).unwrap(), sent)
    }

    #[test]
    fn the_mcap_crate_reads_every_message_and_index_back() {
        let dir = tempfile::tempdir().unwrap();
        let (bytes, sent) = sample(dir.path());
        let read: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.id, m.sequence, m.log_time, m.data.to_vec())
            })
            .collect();
        assert_eq!(read, sent);

        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.message_count, 6_000);
        assert_eq!(stats.channel_message_counts, BTreeMap::from([(0, 4_000), (1, 2_000), (2, 0)]));
        assert_eq!((stats.schema_count, stats.channel_count, stats.metadata_count), (2, 3, 1));
        assert_eq!((stats.message_start_time, stats.message_end_time), (1_000_000, 1_000_000 + 5_999 * 10_000_000));
        assert!(summary.chunk_indexes.len() >= 5, "{} chunks", summary.chunk_indexes.len());
        assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
        assert_eq!(summary.channels[&1].topic, "/b");
        assert_eq!(summary.channels[&2].schema.as_ref().unwrap().name, "primas.A");

        // Through the indexes: each chunk's messages, and each message by its index entry.
        let mut through_chunks = Vec::new();
        let mut through_indexes = 0;
        for index in &summary.chunk_indexes {
            let from_chunk: Vec<_> =
                summary.stream_chunk(&bytes, index).unwrap().map(|m| m.unwrap().sequence).collect();
            assert!(from_chunk.iter().all(|&s| {
                let time = sent[s as usize - 1].2;
                (index.message_start_time..=index.message_end_time).contains(&time)
            }));
            through_chunks.extend(from_chunk);
            for (channel, entries) in summary.read_message_indexes(&bytes, index).unwrap() {
                for entry in entries {
                    let m = summary.seek_message(&bytes, index, &entry).unwrap();
                    assert_eq!((m.channel.id, m.log_time), (channel.id, entry.log_time));
                    through_indexes += 1;
                }
            }
        }
        assert_eq!(through_chunks, (1..=6_000).collect::<Vec<u32>>());
        assert_eq!(through_indexes, 6_000);
        let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
        assert_eq!((meta.name.as_str(), meta.metadata["cameras"].as_str()), ("primas.rig", "six"));
    }

    #[test]
    fn the_data_and_summary_crcs_are_the_files() {
        let dir = tempfile::tempdir().unwrap();
        let (bytes, _) = sample(dir.path());
        let footer = mcap::read::footer(&bytes).unwrap();
        let footer_at = bytes.len() - MAGIC.len() - 29;
        assert_eq!(bytes[footer_at], OP_FOOTER);
        let summary_crc = crc32fast::hash(&bytes[footer.summary_start as usize..bytes.len() - MAGIC.len() - 4]);
        assert_eq!(footer.summary_crc, summary_crc);
        // DataEnd is the record just before the summary: 9 + 4 bytes.
        let data_end = footer.summary_start as usize - 13;
        assert_eq!(bytes[data_end], OP_DATA_END);
        let data_crc = u32::from_le_bytes(bytes[data_end + 9..data_end + 13].try_into().unwrap());
        assert_eq!(data_crc, crc32fast::hash(&bytes[..data_end]));
    }

    #[test]
    fn a_writer_dropped_unfinished_still_ends_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dropped.mcap");
        {
            let mut w = McapWriter::create(&path, "primas test").unwrap();
            let s = w.add_schema("s", "jsonschema", b"{}").unwrap();
            let c = w.add_channel(s, "/a", "json").unwrap();
            w.write_message(c, 1, 5, b"{}").unwrap();
        }
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 1);
        assert_eq!(mcap::Summary::read(&bytes).unwrap().unwrap().stats.unwrap().message_count, 1);
        // Nothing but the log is left beside it (the chunk indexes' file has no name).
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_empty_log_is_a_valid_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.mcap");
        McapWriter::create(&path, "primas test").unwrap().finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 0);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.stats.unwrap().message_count, 0);
        assert!(summary.chunk_indexes.is_empty());
    }
}
