//! `asv log recover`: rewrites a damaged MCAP (a recorder killed before its footer, a cut-off
//! copy, a damaged chunk) as a valid, indexed file with every message that is complete.
//!
//! The input is walked record by record from the start. Each chunk is decoded whole and kept
//! only if it decodes and its CRC matches; the message index records that follow a rejected
//! chunk tell how many messages it held. A chunk cut off by the end of the file is decompressed
//! as far as its bytes go and its complete records are kept. Reading stops at the data end
//! record, or where the record framing itself is broken.

use std::collections::BTreeMap;
use std::io::{BufWriter, Read};
use std::path::Path;

use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{Attachment, MAGIC, McapError};
use serde::Serialize;

use crate::LogError;
use crate::reader::RECORD_LIMIT;
use crate::writer::write_options;

/// What `recover` kept and lost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RecoverReport {
    /// Messages written to the output.
    pub kept: u64,
    /// Messages known to be lost: in rejected chunks, cut off inside a chunk, or on a channel
    /// whose definition was lost.
    pub lost: u64,
    /// Chunks that could not be decoded (or failed their CRC).
    pub damaged_chunks: u64,
    /// Messages kept from a chunk cut off by the end of the file.
    pub salvaged_from_partial_chunk: u64,
    /// Bytes at the end of the input that held no complete record (their messages, if any,
    /// cannot be counted).
    pub unreadable_tail_bytes: u64,
    /// The input already ended with a data end record (it was not truncated).
    pub input_complete: bool,
}

const OPCODE_LEN: usize = 1 + 8;

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    let s = b.get(at..at.checked_add(8)?)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(s);
    Some(u64::from_le_bytes(a))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    let s = b.get(at..at.checked_add(4)?)?;
    Some(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

struct Recovery<W: std::io::Write + std::io::Seek> {
    out: mcap::Writer<W>,
    report: RecoverReport,
    /// Channels defined in the output.
    channels: BTreeMap<u16, ()>,
    /// Counting the message indexes that follow a rejected chunk.
    after_damaged_chunk: bool,
}

impl<W: std::io::Write + std::io::Seek> Recovery<W> {
    /// Applies one record (top level or from a chunk) to the output.
    fn apply(&mut self, rec: Record<'_>, out_path: &Path) -> Result<(), LogError> {
        let err = |e| LogError::write(out_path, e);
        match rec {
            Record::Schema { header, data } => {
                // A schema that conflicts with an earlier one is dropped; its channels then are too.
                match self
                    .out
                    .add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                {
                    Ok(_) | Err(McapError::ConflictingSchemas(_) | McapError::InvalidSchemaId) => {}
                    Err(e) => return Err(err(e)),
                }
            }
            Record::Channel(ch) => {
                match self.out.add_channel_with_id(
                    ch.id,
                    ch.schema_id,
                    &ch.topic,
                    &ch.message_encoding,
                    &ch.metadata,
                ) {
                    Ok(_) => {
                        self.channels.insert(ch.id, ());
                    }
                    Err(McapError::ConflictingChannels(_) | McapError::UnknownSchema(..)) => {}
                    Err(e) => return Err(err(e)),
                }
            }
            Record::Message { header, data } => {
                if self.channels.contains_key(&header.channel_id) {
                    self.out
                        .write_to_known_channel(&header, &data)
                        .map_err(err)?;
                    self.report.kept += 1;
                } else {
                    self.report.lost += 1;
                }
            }
            Record::Metadata(m) => self.out.write_metadata(&m).map_err(err)?,
            Record::Attachment { header, data, .. } => self
                .out
                .attach(&Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(err)?,
            _ => {}
        }
        Ok(())
    }
}

/// Decodes every record of one chunk record (`record`: opcode, length and body), or fails (bad
/// compression, bad CRC, a broken or oversized record). The reader's length limit keeps a
/// corrupt length from allocating without bound.
fn decode_chunk(record: &[u8]) -> Result<Vec<Record<'static>>, McapError> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    let mut rest = record;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { data, opcode } => {
                out.push(mcap::read::parse_record(opcode, data)?.into_owned())
            }
        }
    }
    Ok(out)
}

/// The complete records at the start of a chunk cut off by the end of the file: `rest` is the
/// chunk record from its opcode to the end of the file.
fn salvage_partial_chunk(rest: &[u8]) -> (Vec<Record<'static>>, bool) {
    // Chunk body: start u64, end u64, uncompressed size u64, crc u32, compression string
    // (u32 length + bytes), compressed size u64, then the compressed records.
    let body = &rest[OPCODE_LEN.min(rest.len())..];
    let Some(clen) = u32_at(body, 28) else {
        return (Vec::new(), false);
    };
    let name_end = 32usize.saturating_add(clen as usize);
    let Some(name) = body.get(32..name_end) else {
        return (Vec::new(), false);
    };
    let Some(uncompressed_size) = u64_at(body, 16) else {
        return (Vec::new(), false);
    };
    let Some(data) = body.get(name_end.saturating_add(8)..) else {
        return (Vec::new(), false);
    };
    let limit = (uncompressed_size as usize).min(RECORD_LIMIT);
    let plain = match name {
        b"" => data[..data.len().min(limit)].to_vec(),
        b"zstd" => {
            let mut out = Vec::new();
            if let Ok(dec) = zstd::stream::read::Decoder::new(data) {
                // A truncated frame yields what it decoded, then an error: keep what came.
                let _ = dec.take(limit as u64).read_to_end(&mut out);
            }
            out
        }
        _ => return (Vec::new(), false),
    };
    let mut records = Vec::new();
    let mut at = 0;
    let mut cut_message = false;
    while let (Some(&opcode), Some(len)) = (plain.get(at), u64_at(&plain, at + 1)) {
        let start = at + OPCODE_LEN;
        let Some(body) = usize::try_from(len)
            .ok()
            .and_then(|l| plain.get(start..start.checked_add(l)?))
        else {
            cut_message = opcode == op::MESSAGE;
            break;
        };
        match mcap::read::parse_record(opcode, body) {
            Ok(r) => records.push(r.into_owned()),
            Err(_) => break,
        }
        at = start + body.len();
    }
    (records, cut_message)
}

fn check_start(bytes: &[u8], input: &Path) -> Result<(), LogError> {
    if bytes.is_empty() {
        return Err(LogError::Empty {
            path: input.to_owned(),
        });
    }
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != *MAGIC {
        return Err(LogError::NotMcap {
            path: input.to_owned(),
        });
    }
    Ok(())
}

/// Rewrites `input` as a valid MCAP at `output` (which must not exist) with everything that can
/// be recovered. On failure no output is left behind.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, LogError> {
    let bytes = std::fs::read(input).map_err(|e| LogError::io(input, "reading", e))?;
    check_start(&bytes, input)?;
    if output.exists() {
        return Err(LogError::Invalid(format!(
            "{}: already exists; recover does not overwrite",
            output.display()
        )));
    }
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(output)
        .map_err(|e| LogError::io(output, "creating", e))?;
    let result =
        recover_into(&bytes, input, BufWriter::new(file), output).and_then(|(report, w)| {
            let file = w
                .into_inner()
                .map_err(|e| LogError::io(output, "flushing", e.into_error()))?;
            file.sync_all()
                .map_err(|e| LogError::io(output, "syncing", e))?;
            Ok(report)
        });
    if result.is_err() {
        let _ = std::fs::remove_file(output);
    }
    result
}

/// [`recover`] in memory: the repaired MCAP's bytes (`name` labels errors).
pub fn recover_bytes(input: &[u8], name: &str) -> Result<(RecoverReport, Vec<u8>), LogError> {
    let path = Path::new(name);
    check_start(input, path)?;
    let (report, cursor) = recover_into(input, path, std::io::Cursor::new(Vec::new()), path)?;
    Ok((report, cursor.into_inner()))
}

fn recover_into<W: std::io::Write + std::io::Seek>(
    bytes: &[u8],
    input: &Path,
    w: W,
    output: &Path,
) -> Result<(RecoverReport, W), LogError> {
    let out = write_options()
        .disable_seeking(false)
        .create(w)
        .map_err(|e| LogError::write(output, e))?;
    let mut r = Recovery {
        out,
        report: RecoverReport::default(),
        channels: BTreeMap::new(),
        after_damaged_chunk: false,
    };
    let mut at = MAGIC.len();
    let mut records = 0u64;
    loop {
        let rest = &bytes[at..];
        if rest.is_empty() {
            break;
        }
        let len = u64_at(rest, 1).and_then(|l| usize::try_from(l).ok());
        let body = len.and_then(|l| rest.get(OPCODE_LEN..OPCODE_LEN.checked_add(l)?));
        let opcode = rest[0];
        let Some(body) = body else {
            // The last record is cut off (or its length is garbage): keep what a chunk holds.
            if opcode == op::CHUNK {
                let (recs, cut_message) = salvage_partial_chunk(rest);
                for rec in recs {
                    let is_message = matches!(rec, Record::Message { .. });
                    let kept = r.report.kept;
                    r.apply(rec, output)?;
                    if is_message && r.report.kept > kept {
                        r.report.salvaged_from_partial_chunk += 1;
                    }
                }
                if cut_message {
                    r.report.lost += 1;
                }
            }
            r.report.unreadable_tail_bytes = rest.len() as u64;
            break;
        };
        records += 1;
        at += OPCODE_LEN + body.len();
        if opcode == op::MESSAGE_INDEX && r.after_damaged_chunk {
            if let Ok(Record::MessageIndex(ix)) = mcap::read::parse_record(opcode, body) {
                r.report.lost += ix.records.len() as u64;
            }
            continue;
        }
        r.after_damaged_chunk = false;
        let rec = match mcap::read::parse_record(opcode, body) {
            Ok(rec) => rec,
            Err(_) if opcode == op::CHUNK => {
                r.report.damaged_chunks += 1;
                r.after_damaged_chunk = true;
                continue;
            }
            Err(_) if opcode == op::MESSAGE => {
                r.report.lost += 1;
                continue;
            }
            // Any other unreadable record holds no message.
            Err(_) => continue,
        };
        match rec {
            Record::Chunk { .. } => match decode_chunk(&rest[..OPCODE_LEN + body.len()]) {
                Ok(recs) => {
                    for rec in recs {
                        r.apply(rec, output)?;
                    }
                }
                Err(_) => {
                    r.report.damaged_chunks += 1;
                    r.after_damaged_chunk = true;
                }
            },
            Record::DataEnd(_) | Record::Footer(_) => {
                r.report.input_complete = true;
                break;
            }
            Record::Header(_) => {}
            rec => r.apply(rec, output)?,
        }
    }
    if records == 0 && r.report.kept == 0 {
        return Err(LogError::Truncated {
            path: input.to_owned(),
            detail: "no complete record after the magic bytes: nothing to recover".into(),
        });
    }
    let report = r.report;
    let mut out = r.out;
    out.finish().map_err(|e| LogError::write(output, e))?;
    Ok((report, out.into_inner()))
}
