//! `asv log recover`: rewrites a damaged MCAP (a recorder killed before its footer, a cut-off
//! copy, a damaged chunk) as a valid, indexed file with every message that is complete.
//!
//! The input is read once, record by record from the start, in bounded memory: one record (at
//! most one compressed chunk) at a time, never the whole file. A chunk declaring more than a
//! recorder's chunk can hold ([`crate::reader::CHUNK_LIMIT`], [`INFLATION_LIMIT`]) is refused
//! unread. Each other chunk is decoded twice, one record at a time: a first pass checks every
//! record and the CRC, and only a chunk that passes is copied in a second. The message index
//! records that follow a rejected chunk tell how many messages it held. A chunk cut off by the
//! end of the file is decompressed as far as its bytes go and its complete records are kept.
//! Reading stops at the data end record, or where the record framing itself is broken.

use std::collections::BTreeMap;
use std::io::{BufReader, BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{Record, op};
use mcap::{Attachment, MAGIC, McapError};
use serde::Serialize;

use crate::LogError;
use crate::error::ChunkLimit;
use crate::reader::{
    CHUNK_HEADER_FIXED, INFLATION_LIMIT, INFLATION_SLACK, RECORD_LIMIT, check_chunk_sizes,
    chunk_sizes, for_each_chunk_record,
};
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
    /// Chunks refused unread because they declare more than a recorder's chunk can hold (over
    /// [`crate::reader::CHUNK_LIMIT`] uncompressed, or inflating more than
    /// [`INFLATION_LIMIT`] times); their messages count as lost where an index follows.
    pub refused_chunks: u64,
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

/// The input, read front to back: `remaining` is what the file holds after `pos`.
struct Input<R: Read> {
    r: R,
    remaining: u64,
    pos: u64,
}

impl<R: Read> Input<R> {
    /// Fills `buf` (no more than `remaining`); an error is an I/O error of the file.
    fn read_exact(&mut self, buf: &mut [u8], path: &Path) -> Result<(), LogError> {
        self.r
            .read_exact(buf)
            .map_err(|e| LogError::io(path, "reading", e))?;
        self.remaining -= buf.len() as u64;
        self.pos += buf.len() as u64;
        Ok(())
    }

    /// Skips `n` bytes (at most `remaining`) without holding them.
    fn skip(&mut self, n: u64, path: &Path) -> Result<(), LogError> {
        let copied = std::io::copy(&mut (&mut self.r).take(n), &mut std::io::sink())
            .map_err(|e| LogError::io(path, "reading", e))?;
        if copied != n {
            return Err(LogError::io(
                path,
                "reading",
                std::io::ErrorKind::UnexpectedEof.into(),
            ));
        }
        self.remaining -= n;
        self.pos += n;
        Ok(())
    }
}

struct Recovery<W: std::io::Write + std::io::Seek> {
    out: mcap::Writer<W>,
    report: RecoverReport,
    /// Channels defined in the output.
    channels: BTreeMap<u16, ()>,
    /// Counting the message indexes that follow a rejected chunk.
    after_damaged_chunk: bool,
    /// The first chunk refused for its sizes: offset, uncompressed and compressed size, limit.
    first_refusal: Option<(u64, u64, u64, ChunkLimit)>,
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

/// Reads into `buf` until it is full or `r` ends or fails; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> usize {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            // A truncated frame yields what it decoded, then an error: keep what came.
            Err(_) => break,
        }
    }
    n
}

/// The longest compression name looked at (the known ones are "", "zstd" and "lz4").
const COMPRESSION_NAME_LIMIT: u64 = 64;

impl<W: std::io::Write + std::io::Seek> Recovery<W> {
    /// Counts a chunk refused for its sizes, remembering the first.
    fn refuse(
        &mut self,
        offset: u64,
        uncompressed_size: u64,
        compressed_size: u64,
        limit: ChunkLimit,
    ) {
        self.report.refused_chunks += 1;
        self.after_damaged_chunk = true;
        self.first_refusal
            .get_or_insert((offset, uncompressed_size, compressed_size, limit));
    }

    /// Keeps the complete records at the start of a chunk cut off by the end of the file (its
    /// opcode and length at `at` have been read). The decompressed bytes stream through one
    /// record at a time, at most the chunk's declared size and at most [`INFLATION_LIMIT`] times
    /// the compressed bytes present.
    fn salvage_partial_chunk<R: Read>(
        &mut self,
        input: &mut Input<R>,
        at: u64,
        in_path: &Path,
        out_path: &Path,
    ) -> Result<(), LogError> {
        // Chunk body: start u64, end u64, uncompressed size u64, crc u32, compression string
        // (u32 length + bytes), compressed size u64, then the compressed records.
        let mut fixed = [0u8; CHUNK_HEADER_FIXED];
        if input.remaining < fixed.len() as u64 {
            return Ok(());
        }
        input.read_exact(&mut fixed, in_path)?;
        let name_len = u64::from(u32::from_le_bytes([
            fixed[28], fixed[29], fixed[30], fixed[31],
        ]));
        if name_len > COMPRESSION_NAME_LIMIT || input.remaining < name_len + 8 {
            return Ok(());
        }
        let mut name = vec![0u8; name_len as usize];
        input.read_exact(&mut name, in_path)?;
        let mut size = [0u8; 8];
        input.read_exact(&mut size, in_path)?;
        let uncompressed_size = u64_at(&fixed, 16).unwrap_or(u64::MAX);
        let compressed_size = u64::from_le_bytes(size);
        if let Err(limit) = check_chunk_sizes(uncompressed_size, compressed_size) {
            self.refuse(at, uncompressed_size, compressed_size, limit);
            return Ok(());
        }
        let present = input.remaining.min(compressed_size);
        let limit = uncompressed_size.min(
            present
                .saturating_mul(INFLATION_LIMIT)
                .saturating_add(INFLATION_SLACK),
        );
        let compressed = (&mut input.r).take(present);
        let plain: Box<dyn Read + '_> = match name.as_slice() {
            b"" => Box::new(compressed),
            b"zstd" => match zstd::stream::read::Decoder::new(compressed) {
                Ok(d) => Box::new(d),
                Err(_) => return Ok(()),
            },
            _ => return Ok(()),
        };
        let mut plain = plain.take(limit);
        let mut head = [0u8; OPCODE_LEN];
        let mut body = Vec::new();
        while read_full(&mut plain, &mut head) == OPCODE_LEN {
            let opcode = head[0];
            let Some(len) = u64_at(&head, 1)
                .filter(|&l| l <= RECORD_LIMIT as u64)
                .and_then(|l| usize::try_from(l).ok())
            else {
                break;
            };
            body.resize(len, 0);
            if read_full(&mut plain, &mut body) < len {
                if opcode == op::MESSAGE {
                    self.report.lost += 1;
                }
                break;
            }
            let Ok(rec) = crate::reader::parse_record(opcode, &body) else {
                break;
            };
            let kept = self.report.kept;
            self.apply(rec, out_path)?;
            if opcode == op::MESSAGE && self.report.kept > kept {
                self.report.salvaged_from_partial_chunk += 1;
            }
        }
        Ok(())
    }

    /// One complete chunk record (`body`, found at `at`): refused for its sizes, skipped as
    /// damaged when any of it fails to decode (a first pass decodes and checks it all), else
    /// every record applied (a second pass). Memory: the compressed chunk and one record.
    fn chunk(&mut self, body: &[u8], at: u64, out_path: &Path) -> Result<(), LogError> {
        let Some((uncompressed_size, declared)) = chunk_sizes(body) else {
            self.report.damaged_chunks += 1;
            self.after_damaged_chunk = true;
            return Ok(());
        };
        let compressed_size = declared.min(body.len() as u64);
        if let Err(limit) = check_chunk_sizes(uncompressed_size, compressed_size) {
            self.refuse(at, uncompressed_size, compressed_size, limit);
            return Ok(());
        }
        let valid = for_each_chunk_record(
            body,
            |e| e,
            |opcode, data| crate::reader::parse_record(opcode, data).map(|_| ()),
        );
        if valid.is_err() {
            self.report.damaged_chunks += 1;
            self.after_damaged_chunk = true;
            return Ok(());
        }
        for_each_chunk_record(
            body,
            |e| LogError::Corrupt {
                path: out_path.to_owned(),
                detail: format!("chunk at byte {at} changed between two reads: {e}"),
            },
            |opcode, data| match crate::reader::parse_record(opcode, data) {
                Ok(rec) => self.apply(rec, out_path),
                Err(e) => Err(LogError::Corrupt {
                    path: out_path.to_owned(),
                    detail: format!("chunk at byte {at} changed between two reads: {e}"),
                }),
            },
        )
    }
}

/// Reads the magic bytes at the start of the input.
fn check_start<R: Read>(input: &mut Input<R>, path: &Path) -> Result<(), LogError> {
    if input.remaining == 0 {
        return Err(LogError::Empty {
            path: path.to_owned(),
        });
    }
    if input.remaining < MAGIC.len() as u64 {
        return Err(LogError::NotMcap {
            path: path.to_owned(),
        });
    }
    let mut magic = [0u8; 8];
    input.read_exact(&mut magic, path)?;
    if magic != *MAGIC {
        return Err(LogError::NotMcap {
            path: path.to_owned(),
        });
    }
    Ok(())
}

/// Where `recover` writes before the output is complete: a hidden file beside it.
fn partial_path(output: &Path) -> Result<PathBuf, LogError> {
    let name = output
        .file_name()
        .ok_or_else(|| LogError::Invalid(format!("{}: not a file name", output.display())))?;
    Ok(output.with_file_name(format!(
        ".{}.{}.partial",
        name.to_string_lossy(),
        std::process::id()
    )))
}

/// Removes what an earlier `recover` into `output` left when it was killed: its hidden partial
/// file, whose name carries the pid of a process that no longer runs. Another recover still
/// writing (its pid alive) is left alone.
fn remove_stale_partials(output: &Path) {
    let (Some(dir), Some(name)) = (output.parent(), output.file_name()) else {
        return;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let prefix = format!(".{}.", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.filter_map(Result::ok) {
        let file = e.file_name();
        let pid = file
            .to_str()
            .and_then(|f| f.strip_prefix(&prefix))
            .and_then(|f| f.strip_suffix(".partial"))
            .and_then(|pid| pid.parse::<u32>().ok());
        if let Some(pid) = pid
            && !Path::new(&format!("/proc/{pid}")).exists()
        {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Gives the complete `partial` file its name `output`, never replacing an existing file (a
/// hard link fails if the name is taken; a file system without hard links gets a rename).
fn publish(partial: &Path, output: &Path) -> Result<(), LogError> {
    match std::fs::hard_link(partial, output) {
        Ok(()) => {
            let _ = std::fs::remove_file(partial);
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(already_exists(output)),
        Err(_) => std::fs::rename(partial, output)
            .map_err(|e| LogError::io(output, "renaming the finished output into place", e)),
    }
}

fn already_exists(output: &Path) -> LogError {
    LogError::Invalid(format!(
        "{}: already exists; recover does not overwrite",
        output.display()
    ))
}

/// Rewrites `input` as a valid MCAP at `output` (which must not exist) with everything that can
/// be recovered. The input is read once, front to back, in bounded memory (one record, at most
/// one compressed chunk, at a time). The output is written to a hidden file beside it and
/// renamed when complete: on failure nothing is left behind (and what a killed recover into
/// the same output left is removed first).
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, LogError> {
    let file = std::fs::File::open(input).map_err(|e| LogError::io(input, "opening", e))?;
    let len = file
        .metadata()
        .map_err(|e| LogError::io(input, "reading", e))?
        .len();
    if output.symlink_metadata().is_ok() {
        return Err(already_exists(output));
    }
    remove_stale_partials(output);
    let partial = partial_path(output)?;
    let out = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&partial)
        .map_err(|e| LogError::io(&partial, "creating", e))?;
    let result = recover_stream(
        BufReader::new(file),
        len,
        input,
        BufWriter::new(out),
        output,
    )
    .and_then(|(report, w)| {
        let file = w
            .into_inner()
            .map_err(|e| LogError::io(output, "flushing", e.into_error()))?;
        file.sync_all()
            .map_err(|e| LogError::io(output, "syncing", e))?;
        publish(&partial, output)?;
        Ok(report)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    result
}

/// [`recover`] in memory: the repaired MCAP's bytes (`name` labels errors).
pub fn recover_bytes(input: &[u8], name: &str) -> Result<(RecoverReport, Vec<u8>), LogError> {
    let path = Path::new(name);
    let (report, cursor) = recover_stream(
        input,
        input.len() as u64,
        path,
        std::io::Cursor::new(Vec::new()),
        path,
    )?;
    Ok((report, cursor.into_inner()))
}

fn recover_stream<R: Read, W: std::io::Write + std::io::Seek>(
    input: R,
    len: u64,
    in_path: &Path,
    w: W,
    output: &Path,
) -> Result<(RecoverReport, W), LogError> {
    let mut input = Input {
        r: input,
        remaining: len,
        pos: 0,
    };
    check_start(&mut input, in_path)?;
    let out = write_options()
        .disable_seeking(false)
        .create(w)
        .map_err(|e| LogError::write(output, e))?;
    let mut r = Recovery {
        out,
        report: RecoverReport::default(),
        channels: BTreeMap::new(),
        after_damaged_chunk: false,
        first_refusal: None,
    };
    let mut records = 0u64;
    let mut body = Vec::new();
    while input.remaining > 0 {
        let at = input.pos;
        if input.remaining < OPCODE_LEN as u64 {
            r.report.unreadable_tail_bytes = input.remaining;
            break;
        }
        let mut head = [0u8; OPCODE_LEN];
        input.read_exact(&mut head, in_path)?;
        let opcode = head[0];
        let len = u64_at(&head, 1).unwrap_or(u64::MAX);
        if len > input.remaining {
            // The last record is cut off (or its length is garbage): keep what a chunk holds.
            let tail = OPCODE_LEN as u64 + input.remaining;
            if opcode == op::CHUNK {
                r.salvage_partial_chunk(&mut input, at, in_path, output)?;
            }
            r.report.unreadable_tail_bytes = tail;
            break;
        }
        records += 1;
        if len > RECORD_LIMIT as u64 {
            // Never held in memory: no record of the recorder is this large.
            let mut prefix = [0u8; 256];
            let n = prefix.len().min(len as usize);
            input.read_exact(&mut prefix[..n], in_path)?;
            input.skip(len - n as u64, in_path)?;
            match (opcode, chunk_sizes(&prefix[..n])) {
                (op::CHUNK, Some((uncompressed, _))) => {
                    r.refuse(at, uncompressed, len, ChunkLimit::Size)
                }
                (op::CHUNK, None) => {
                    r.report.damaged_chunks += 1;
                    r.after_damaged_chunk = true;
                }
                (op::MESSAGE, _) => r.report.lost += 1,
                _ => {}
            }
            continue;
        }
        body.resize(len as usize, 0);
        input.read_exact(&mut body, in_path)?;
        if opcode == op::MESSAGE_INDEX && r.after_damaged_chunk {
            if let Ok(Record::MessageIndex(ix)) = crate::reader::parse_record(opcode, &body) {
                r.report.lost += ix.records.len() as u64;
            }
            continue;
        }
        r.after_damaged_chunk = false;
        if opcode == op::CHUNK {
            r.chunk(&body, at, output)?;
            continue;
        }
        let rec = match crate::reader::parse_record(opcode, &body) {
            Ok(rec) => rec,
            Err(_) if opcode == op::MESSAGE => {
                r.report.lost += 1;
                continue;
            }
            // Any other unreadable record holds no message.
            Err(_) => continue,
        };
        match rec {
            Record::DataEnd(_) | Record::Footer(_) => {
                r.report.input_complete = true;
                break;
            }
            Record::Header(_) => {}
            rec => r.apply(rec, output)?,
        }
    }
    if r.report.kept == 0
        && let Some((offset, uncompressed_size, compressed_size, limit)) = r.first_refusal
    {
        // Nothing but refused chunks: say why rather than write an empty log.
        return Err(LogError::ChunkTooLarge {
            path: in_path.to_owned(),
            offset,
            uncompressed_size,
            compressed_size,
            limit,
        });
    }
    if records == 0 && r.report.kept == 0 {
        return Err(LogError::Truncated {
            path: in_path.to_owned(),
            detail: "no complete record after the magic bytes: nothing to recover".into(),
        });
    }
    let report = r.report;
    let mut out = r.out;
    out.finish().map_err(|e| LogError::write(output, e))?;
    Ok((report, out.into_inner()))
}
