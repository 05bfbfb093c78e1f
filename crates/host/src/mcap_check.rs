//! A check of an MCAP file's records before the `mcap` crate parses them. That parser trusts
//! the length prefix of every string and byte field inside a record (it reserves what the
//! prefix claims before reading), so one damaged prefix can ask for gigabytes and abort the
//! process. Here every length-prefixed field of every record (and of every chunk's records,
//! decompressed) must fit in its record; the file is read only up to the first record that
//! does not, which then reads as a truncated file.

/// The fields of a record, in order, as far as their lengths matter.
#[derive(Clone, Copy)]
enum Field {
    Fixed(usize),
    /// `u32` length, then that many bytes (MCAP's strings and u32-prefixed bytes).
    Str,
    /// `u64` length, then that many bytes.
    Bytes64,
    /// `u32` byte length of `string → string` entries.
    StringMap,
    /// `u32` byte length of fixed-size entries.
    Array32,
    /// The rest of the record.
    Rest,
}

use Field::{Array32, Bytes64, Fixed, Rest, Str, StringMap};

fn shape(opcode: u8) -> &'static [Field] {
    match opcode {
        0x01 => &[Str, Str],                                     // Header
        0x02 => &[Fixed(20)],                                    // Footer
        0x03 => &[Fixed(2), Str, Str, Str],                      // Schema
        0x04 => &[Fixed(4), Str, Str, StringMap],                // Channel
        0x05 => &[Fixed(22), Rest],                              // Message
        0x06 => &[Fixed(28), Str, Bytes64],                      // Chunk
        0x07 => &[Fixed(2), Array32],                            // MessageIndex
        0x08 => &[Fixed(32), Array32, Fixed(8), Str, Fixed(16)], // ChunkIndex
        0x09 => &[Fixed(16), Str, Str, Bytes64, Fixed(4)],       // Attachment
        0x0A => &[Fixed(40), Str, Str],                          // AttachmentIndex
        0x0B => &[Fixed(42), Array32],                           // Statistics
        0x0C => &[Str, StringMap],                               // Metadata
        0x0D => &[Fixed(16), Str],                               // MetadataIndex
        0x0E => &[Fixed(17)],                                    // SummaryOffset
        0x0F => &[Fixed(4)],                                     // DataEnd
        _ => &[Rest],                                            // unknown: skipped by readers
    }
}

fn u32_at(b: &[u8], at: usize) -> Option<usize> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize)
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

/// The largest chunk, decompressed, that is read.
const MAX_CHUNK: usize = 1 << 30;

/// Whether a record body of `opcode` holds its fields; for a chunk, also its records
/// (`largest_chunk` grows to the largest decompressed chunk seen; `records`, when given,
/// receives a zstd or uncompressed chunk's records as checked).
pub(crate) fn record_ok(
    opcode: u8,
    body: &[u8],
    largest_chunk: &mut usize,
    mut records_out: Option<&mut Vec<u8>>,
) -> bool {
    let mut at = 0usize;
    let mut chunk_compression: Option<&[u8]> = None;
    let mut chunk_records: Option<&[u8]> = None;
    for field in shape(opcode) {
        let end = match field {
            Fixed(n) => at.checked_add(*n),
            Str | Array32 => u32_at(body, at).and_then(|n| (at + 4).checked_add(n)),
            Bytes64 => u64_at(body, at).and_then(|n| usize::try_from(n).ok()).and_then(|n| (at + 8).checked_add(n)),
            StringMap => {
                let Some(n) = u32_at(body, at) else { return false };
                let Some(map) = body.get(at + 4..at + 4 + n) else { return false };
                // Entries: key and value strings, each inside the map.
                let mut m = 0;
                while m < map.len() {
                    for _ in 0..2 {
                        match u32_at(map, m).and_then(|l| (m + 4).checked_add(l)) {
                            Some(e) if e <= map.len() => m = e,
                            _ => return false,
                        }
                    }
                }
                Some(at + 4 + n)
            }
            Rest => Some(body.len()),
        };
        let Some(end) = end.filter(|&e| e <= body.len()) else { return false };
        if opcode == 0x06 {
            match field {
                Str => chunk_compression = body.get(at + 4..end),
                Bytes64 => chunk_records = body.get(at + 8..end),
                _ => {}
            }
        }
        at = end;
    }
    if let (Some(compression), Some(records)) = (chunk_compression, chunk_records) {
        let Some(claimed) = u64_at(body, 16).and_then(|n| usize::try_from(n).ok()) else { return false };
        if claimed > MAX_CHUNK {
            return false;
        }
        let decompressed;
        let inner = match compression {
            b"" => records,
            b"zstd" => {
                // Streamed, so that memory follows the data, not the claim; then the claim
                // must be what the data are.
                use std::io::Read as _;
                let Ok(decoder) = zstd::stream::read::Decoder::new(records) else { return false };
                let mut out = Vec::new();
                if decoder.take(claimed as u64 + 1).read_to_end(&mut out).is_err() || out.len() != claimed {
                    return false;
                }
                decompressed = out;
                &decompressed[..]
            }
            // lz4 and others: left to the reader, which fails on them cleanly or reads them.
            _ => {
                if let Some(out) = records_out.as_deref_mut() {
                    out.clear();
                }
                return true;
            }
        };
        *largest_chunk = (*largest_chunk).max(inner.len());
        // Inside a chunk a record is bounded by the chunk's decompressed data.
        let sound = records_ok(inner, inner.len(), largest_chunk) == inner.len();
        if sound && let Some(out) = records_out {
            out.clear();
            out.extend_from_slice(inner);
        }
        return sound;
    }
    true
}

/// The length of the prefix of `records` (opcode, u64 length, body, …) whose records hold.
fn records_ok(records: &[u8], limit: usize, largest_chunk: &mut usize) -> usize {
    let mut at = 0usize;
    while at < records.len() {
        let Some(&opcode) = records.get(at) else { break };
        let Some(len) = u64_at(records, at + 1).and_then(|n| usize::try_from(n).ok()) else { break };
        if len > limit {
            break;
        }
        let Some(body) = (at + 9).checked_add(len).and_then(|end| records.get(at + 9..end)) else { break };
        if !record_ok(opcode, body, largest_chunk, None) {
            break;
        }
        at += 9 + len;
    }
    at
}

/// The length of the prefix of an MCAP file (magic included) whose records all hold (each
/// record at most as long as the file), and the largest chunk it holds, decompressed: the
/// record length the reader must accept.
pub fn sound_prefix(file: &[u8]) -> (usize, usize) {
    const MAGIC: usize = 8;
    if file.len() < MAGIC {
        return (file.len(), file.len());
    }
    let body = &file[MAGIC..];
    let mut largest_chunk = 0;
    let good = records_ok(body, file.len(), &mut largest_chunk);
    let limit = file.len().max(largest_chunk);
    // The closing magic after the footer is not a record.
    if good + MAGIC == body.len() && body.get(good..) == Some(&file[..MAGIC]) {
        return (file.len(), limit);
    }
    (MAGIC + good, limit)
}
