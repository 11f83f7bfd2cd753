//! Reading a log back into the message structs. Every defect of the input is a [`LogError`]:
//! empty, not MCAP, truncated (a recorder killed before its footer), corrupted (bad lengths,
//! CRCs or compression) or undecodable messages.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

use asv_shared::messages::{
    Event, LoopStats, OperatorAuditMsg, ReferenceMsg, ThrustCommand, VesselState,
};
use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{MAGIC, McapError};

use crate::LogError;
use crate::error::ChunkLimit;
use crate::format::{CONFIG_ATTACHMENT, LogMessage, MESSAGE_ENCODING, METADATA_NAME, PoseStamped};
use crate::writer::RunInfo;

/// The largest record accepted (the recorder's are a few kB); guards against corrupt lengths.
pub(crate) const RECORD_LIMIT: usize = 64 << 20;

/// The largest declared uncompressed size of a chunk that is decoded, bytes (the recorder
/// closes a chunk at 1 MiB).
pub const CHUNK_LIMIT: u64 = 64 << 20;

/// The most uncompressed bytes per compressed byte a chunk may declare (plus
/// [`INFLATION_SLACK`]). The recorder's chunks inflate 2 to 4 times (a moving vessel, measured on
/// real logs), about 8 times for a vessel at rest (`recorder/tests/log_io.rs`); a chunk
/// claiming more than 32 is a crafted or
/// corrupt file, and decoding it would make a small file take memory without bound. With this
/// limit, reading a log takes memory at most about `INFLATION_LIMIT` times its size.
pub const INFLATION_LIMIT: u64 = 32;

/// Uncompressed bytes every chunk may have beyond [`INFLATION_LIMIT`] times its compressed size
/// (so that tiny chunks, which compress badly or not at all, are never refused).
pub const INFLATION_SLACK: u64 = 4096;

/// Checks a chunk's declared sizes against [`CHUNK_LIMIT`] and [`INFLATION_LIMIT`].
pub fn check_chunk_sizes(uncompressed_size: u64, compressed_size: u64) -> Result<(), ChunkLimit> {
    if uncompressed_size > CHUNK_LIMIT {
        return Err(ChunkLimit::Size);
    }
    let allowed = compressed_size
        .saturating_mul(INFLATION_LIMIT)
        .saturating_add(INFLATION_SLACK);
    if uncompressed_size > allowed {
        return Err(ChunkLimit::Inflation);
    }
    Ok(())
}

/// The fixed part of a chunk record's body: start time, end time, uncompressed size,
/// uncompressed CRC, the length of the compression name.
pub(crate) const CHUNK_HEADER_FIXED: usize = 8 + 8 + 8 + 4 + 4;

/// A chunk's declared `(uncompressed size, compressed size)`, from the start of its record
/// body; `None` if `body` is too short to hold them.
pub(crate) fn chunk_sizes(body: &[u8]) -> Option<(u64, u64)> {
    let uncompressed = le_u64(body.get(16..24)?);
    let name_len = usize::try_from(le_u32(body.get(28..32)?)).ok()?;
    let at = CHUNK_HEADER_FIXED.checked_add(name_len)?;
    let compressed = le_u64(body.get(at..at.checked_add(8)?)?);
    Some((uncompressed, compressed))
}

/// Checks the chunk record `body` (complete, found at `offset`) before it is decoded.
fn check_chunk(path: &Path, offset: u64, body: &[u8]) -> Result<(), LogError> {
    let Some((uncompressed_size, declared)) = chunk_sizes(body) else {
        return Err(corrupt(
            path,
            format!("chunk at byte {offset}: shorter than its header"),
        ));
    };
    let compressed_size = declared.min(body.len() as u64);
    check_chunk_sizes(uncompressed_size, compressed_size).map_err(|limit| LogError::ChunkTooLarge {
        path: path.to_owned(),
        offset,
        uncompressed_size,
        compressed_size,
        limit,
    })
}

/// Decodes the records of one complete chunk record (`body`: the record without its opcode and
/// length) one at a time, calling `on_record(opcode, data)` for each; the chunk CRC is checked
/// at its end. Memory: one record at a time (at most [`RECORD_LIMIT`]), never the whole chunk.
pub(crate) fn for_each_chunk_record<E>(
    body: &[u8],
    mcap_error: impl Fn(McapError) -> E,
    mut on_record: impl FnMut(u8, &[u8]) -> Result<(), E>,
) -> Result<(), E> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    let mut head = [0u8; 9];
    head[0] = op::CHUNK;
    head[1..].copy_from_slice(&(body.len() as u64).to_le_bytes());
    let mut input = (&head[..]).chain(body);
    while let Some(event) = reader.next_event() {
        match event.map_err(&mcap_error)? {
            LinearReadEvent::ReadRequest(need) => {
                let buf = reader.insert(need);
                // Reading from memory: never fails, 0 at the end (the reader then reports it).
                let got = input.read(buf).unwrap_or(0);
                reader.notify_read(got);
            }
            LinearReadEvent::Record { data, opcode } => on_record(opcode, data)?,
        }
    }
    Ok(())
}

/// A decoded log: every message of the known topics, in file order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Log {
    pub states: Vec<VesselState>,
    pub commands: Vec<ThrustCommand>,
    pub references: Vec<ReferenceMsg>,
    pub events: Vec<Event>,
    pub loop_stats: Vec<LoopStats>,
    /// The audit trail of operator requests (`/asv/operator`).
    pub operator: Vec<OperatorAuditMsg>,
    /// The run's configuration (TOML) as stored by the recorder, if any.
    pub config_toml: Option<String>,
    /// The version of the software that wrote the log, if stored.
    pub version: Option<String>,
    /// The rest of the run info (instance, start time), if stored.
    pub info: Option<RunInfo>,
    /// Messages per channel topic, every channel included (also `/asv/pose` and unknown ones).
    pub topic_counts: BTreeMap<String, u64>,
}

/// A message of a known topic, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Payload {
    State(VesselState),
    Pose(PoseStamped),
    Command(ThrustCommand),
    Reference(ReferenceMsg),
    Event(Event),
    LoopStats(LoopStats),
    Operator(OperatorAuditMsg),
}

/// One message with its MCAP times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timed {
    /// When the recorder received it (wall clock ns).
    pub log_time_ns: u64,
    /// The sender's stamp (wall clock ns).
    pub publish_time_ns: u64,
    /// MCAP sequence (the sender's seq modulo 2^32).
    pub sequence: u32,
    pub payload: Payload,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    State,
    Pose,
    Command,
    Reference,
    Events,
    LoopStats,
    Operator,
    /// A channel of another topic: counted, not decoded.
    Other,
}

impl Kind {
    /// The decoded topics: kind, topic, schema name and this version's schema text.
    const KNOWN: [(Self, &'static str, &'static str, &'static str); 7] = [
        (
            Self::State,
            VesselState::TOPIC,
            VesselState::SCHEMA_NAME,
            VesselState::SCHEMA,
        ),
        (
            Self::Pose,
            PoseStamped::TOPIC,
            PoseStamped::SCHEMA_NAME,
            PoseStamped::SCHEMA,
        ),
        (
            Self::Command,
            ThrustCommand::TOPIC,
            ThrustCommand::SCHEMA_NAME,
            ThrustCommand::SCHEMA,
        ),
        (
            Self::Reference,
            ReferenceMsg::TOPIC,
            ReferenceMsg::SCHEMA_NAME,
            ReferenceMsg::SCHEMA,
        ),
        (
            Self::Events,
            Event::TOPIC,
            Event::SCHEMA_NAME,
            Event::SCHEMA,
        ),
        (
            Self::LoopStats,
            LoopStats::TOPIC,
            LoopStats::SCHEMA_NAME,
            LoopStats::SCHEMA,
        ),
        (
            Self::Operator,
            OperatorAuditMsg::TOPIC,
            OperatorAuditMsg::SCHEMA_NAME,
            OperatorAuditMsg::SCHEMA,
        ),
    ];

    /// The kind of a channel's topic and the schema name it must have.
    fn of(topic: &str) -> (Self, Option<&'static str>) {
        Self::KNOWN
            .iter()
            .find(|k| k.1 == topic)
            .map_or((Self::Other, None), |k| (k.0, Some(k.2)))
    }

    /// How to decode payloads of the schema `name` written with the schema text `text`
    /// ([`crate::schema::layout`]); all fields for a schema this reader does not decode.
    fn layout(name: &str, text: &[u8]) -> Result<Option<usize>, String> {
        match Self::KNOWN.iter().find(|k| k.2 == name) {
            Some(k) => match std::str::from_utf8(text) {
                Ok(text) => crate::schema::layout(text, k.3),
                Err(_) => Err("its schema text is not UTF-8".into()),
            },
            None => Ok(None),
        }
    }
}

struct ChannelInfo {
    kind: Kind,
    topic: String,
    count: u64,
    /// The fields of this version's schema its payloads have, if not all (an older log).
    fields: Option<usize>,
}

/// A schema record: name, encoding, and how its payloads decode ([`Kind::layout`]).
struct SchemaInfo {
    name: String,
    encoding: String,
    layout: Result<Option<usize>, String>,
}

/// What a scan found besides the messages.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScanSummary {
    pub info: Option<RunInfo>,
    pub config_attachment: Option<String>,
    /// Messages per channel topic.
    pub topic_counts: BTreeMap<String, u64>,
}

struct Scanner<'p> {
    path: &'p Path,
    schemas: HashMap<u16, SchemaInfo>,
    channels: HashMap<u16, ChannelInfo>,
    summary: ScanSummary,
    past_data_end: bool,
}

fn corrupt(path: &Path, detail: impl Into<String>) -> LogError {
    LogError::Corrupt {
        path: path.to_owned(),
        detail: detail.into(),
    }
}

fn classify(path: &Path, e: McapError, offset: u64) -> LogError {
    match e {
        McapError::UnexpectedEof => LogError::Truncated {
            path: path.to_owned(),
            detail: format!(
                "the file ends inside a record or before its footer, after {offset} bytes"
            ),
        },
        McapError::BadMagic => LogError::NotMcap {
            path: path.to_owned(),
        },
        McapError::Io(e) => LogError::io(path, "reading", e),
        e => corrupt(path, format!("{e} (near byte {offset})")),
    }
}

fn le_u16(b: &[u8]) -> u16 {
    u16::from_le_bytes([b[0], b[1]])
}
fn le_u32(b: &[u8]) -> u32 {
    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
}
fn le_u64(b: &[u8]) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

impl Scanner<'_> {
    fn record(
        &mut self,
        opcode: u8,
        data: &[u8],
        on_message: &mut dyn FnMut(Timed) -> Result<(), LogError>,
    ) -> Result<(), LogError> {
        if opcode == op::MESSAGE {
            return self.message(data, on_message);
        }
        if self.past_data_end {
            // The summary repeats definitions; the data section has been read.
            return Ok(());
        }
        let rec = parse_record(opcode, data)
            .map_err(|e| corrupt(self.path, format!("record 0x{opcode:02x}: {e}")))?;
        match rec {
            Record::Schema { header, data } => {
                if header.id == 0 {
                    return Err(corrupt(self.path, "schema with id 0"));
                }
                if let Some(old) = self.schemas.get(&header.id) {
                    if (&old.name, &old.encoding) != (&header.name, &header.encoding) {
                        return Err(corrupt(
                            self.path,
                            format!("schema {} redefined differently", header.id),
                        ));
                    }
                    return Ok(());
                }
                let layout = Kind::layout(&header.name, &data);
                self.schemas.insert(
                    header.id,
                    SchemaInfo {
                        name: header.name.clone(),
                        encoding: header.encoding.clone(),
                        layout,
                    },
                );
            }
            Record::Channel(ch) => {
                let (kind, expected) = Kind::of(&ch.topic);
                let mut fields = None;
                if let Some(expected) = expected {
                    let decode_error = |reason: String| LogError::Decode {
                        path: self.path.to_owned(),
                        topic: ch.topic.clone(),
                        index: 0,
                        reason,
                    };
                    let schema = self.schemas.get(&ch.schema_id);
                    let name = schema.map(|s| s.name.as_str());
                    if name != Some(expected) || ch.message_encoding != MESSAGE_ENCODING {
                        return Err(decode_error(format!(
                            "channel has schema {:?} with encoding {:?}; expected {expected} in {MESSAGE_ENCODING}",
                            name.unwrap_or("(none)"),
                            ch.message_encoding
                        )));
                    }
                    if let Some(schema) = schema {
                        fields = schema.layout.clone().map_err(|why| {
                            decode_error(format!(
                                "the log's schema {expected} cannot be read by this version: {why}"
                            ))
                        })?;
                    }
                } else if ch.schema_id != 0 && !self.schemas.contains_key(&ch.schema_id) {
                    return Err(corrupt(
                        self.path,
                        format!(
                            "channel {} refers to unknown schema {}",
                            ch.topic, ch.schema_id
                        ),
                    ));
                }
                match self.channels.get(&ch.id) {
                    Some(old) if old.topic != ch.topic => {
                        return Err(corrupt(
                            self.path,
                            format!("channel {} redefined as {}", old.topic, ch.topic),
                        ));
                    }
                    Some(_) => {}
                    None => {
                        self.channels.insert(
                            ch.id,
                            ChannelInfo {
                                kind,
                                topic: ch.topic,
                                count: 0,
                                fields,
                            },
                        );
                    }
                }
            }
            Record::Metadata(m) if m.name == METADATA_NAME => {
                self.summary.info = Some(RunInfo::from_metadata(&m.metadata));
            }
            Record::Attachment { header, data, .. } if header.name == CONFIG_ATTACHMENT => {
                self.summary.config_attachment = Some(String::from_utf8_lossy(&data).into_owned());
            }
            Record::DataEnd(_) => self.past_data_end = true,
            _ => {}
        }
        Ok(())
    }

    fn message(
        &mut self,
        data: &[u8],
        on_message: &mut dyn FnMut(Timed) -> Result<(), LogError>,
    ) -> Result<(), LogError> {
        const HEADER: usize = 2 + 4 + 8 + 8;
        if data.len() < HEADER {
            return Err(corrupt(self.path, "message record shorter than its header"));
        }
        let channel_id = le_u16(&data[0..]);
        let sequence = le_u32(&data[2..]);
        let log_time_ns = le_u64(&data[6..]);
        let publish_time_ns = le_u64(&data[14..]);
        let payload = &data[HEADER..];
        let Some(ch) = self.channels.get_mut(&channel_id) else {
            return Err(corrupt(
                self.path,
                format!("message on unknown channel {channel_id}"),
            ));
        };
        let index = ch.count;
        ch.count += 1;
        let fields = ch.fields;
        let decoded = match ch.kind {
            Kind::State => VesselState::decode_fields(payload, fields).map(Payload::State),
            Kind::Pose => PoseStamped::decode_fields(payload, fields).map(|mut p| {
                p.seq = u64::from(sequence);
                Payload::Pose(p)
            }),
            Kind::Command => ThrustCommand::decode_fields(payload, fields).map(Payload::Command),
            Kind::Reference => ReferenceMsg::decode_fields(payload, fields).map(Payload::Reference),
            Kind::Events => Event::decode_fields(payload, fields).map(Payload::Event),
            Kind::LoopStats => LoopStats::decode_fields(payload, fields).map(Payload::LoopStats),
            Kind::Operator => {
                OperatorAuditMsg::decode_fields(payload, fields).map(Payload::Operator)
            }
            Kind::Other => return Ok(()),
        };
        let payload = decoded.map_err(|e| LogError::Decode {
            path: self.path.to_owned(),
            topic: ch.topic.clone(),
            index,
            reason: e.to_string(),
        })?;
        on_message(Timed {
            log_time_ns,
            publish_time_ns,
            sequence,
            payload,
        })
    }
}

/// `mcap::read::parse_record`, but an attachment record shorter than its own header plus CRC is
/// an error: mcap 0.26 slices `body[header_len..len - 4]` and panics on one (found by the
/// `read_log` fuzz target; regression test in recorder/tests/log_io.rs).
pub fn parse_record(opcode: u8, body: &[u8]) -> Result<Record<'_>, McapError> {
    if opcode == op::ATTACHMENT {
        let need = attachment_header_len(body).and_then(|h| h.checked_add(4));
        if need.is_none_or(|n| n > body.len()) {
            return Err(McapError::BadAttachmentLength {
                header: need.map_or(u64::MAX, |n| n as u64),
                available: body.len() as u64,
            });
        }
    }
    mcap::read::parse_record(opcode, body)
}

/// The length of an attachment record's header (log time, create time, name, media type, data
/// length); `None` if the body ends inside it.
fn attachment_header_len(body: &[u8]) -> Option<usize> {
    let string_end = |at: usize| -> Option<usize> {
        let len = u32::from_le_bytes(body.get(at..at.checked_add(4)?)?.try_into().ok()?);
        (at + 4)
            .checked_add(len as usize)
            .filter(|&end| end <= body.len())
    };
    let media_end = string_end(string_end(16)?)?;
    media_end.checked_add(8).filter(|&end| end <= body.len())
}

/// The first bytes of a log, up to the magic's length (short reads retried), checked to begin
/// MCAP's magic: [`LogError::Empty`] for none, [`LogError::NotMcap`] for others; with how many
/// were read (fewer than the magic's length: a truncated file).
fn read_magic(input: &mut impl Read, path: &Path) -> Result<([u8; MAGIC.len()], usize), LogError> {
    let mut head = [0u8; MAGIC.len()];
    let mut n = 0;
    while n < head.len() {
        match input.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(LogError::io(path, "reading", e)),
        }
    }
    if n == 0 {
        return Err(LogError::Empty {
            path: path.to_owned(),
        });
    }
    if head[..n] != MAGIC[..n] {
        return Err(LogError::NotMcap {
            path: path.to_owned(),
        });
    }
    Ok((head, n))
}

/// Reads the log from `input` (named `path` in errors), calling `on_message` for each message
/// of a known topic in file order. The whole file is checked: start and end magic, chunk CRCs,
/// every record. An error `on_message` returns ends the scan there and is returned as it is
/// ([`LogError::Stopped`] for a caller that stops on purpose).
pub fn scan(
    input: impl Read,
    path: &Path,
    mut on_message: impl FnMut(Timed) -> Result<(), LogError>,
) -> Result<ScanSummary, LogError> {
    let mut input = input;
    let (head, n) = read_magic(&mut input, path)?;
    if n < MAGIC.len() {
        return Err(LogError::Truncated {
            path: path.to_owned(),
            detail: format!("only {n} bytes"),
        });
    }
    let mut input = (&head[..]).chain(input);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_emit_chunks(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    let mut scanner = Scanner {
        path,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        summary: ScanSummary::default(),
        past_data_end: false,
    };
    let mut offset = 0u64;
    // Where the next top-level record starts.
    let mut record_at = MAGIC.len() as u64;
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let buf = reader.insert(need.clamp(4096, 1 << 20));
                let got = loop {
                    match input.read(buf) {
                        Ok(k) => break k,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(e) => return Err(LogError::io(path, "reading", e)),
                    }
                };
                reader.notify_read(got);
                offset += got as u64;
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                let at = record_at;
                record_at += 9 + data.len() as u64;
                if opcode == op::CHUNK {
                    check_chunk(path, at, data)?;
                    for_each_chunk_record(
                        data,
                        |e| corrupt(path, format!("chunk at byte {at}: {e}")),
                        |opcode, data| scanner.record(opcode, data, &mut on_message),
                    )?;
                } else {
                    scanner.record(opcode, data, &mut on_message)?;
                }
            }
            Err(e) => return Err(classify(path, e, offset)),
        }
    }
    let mut summary = scanner.summary;
    summary.topic_counts = scanner
        .channels
        .into_values()
        .map(|c| (c.topic, c.count))
        .fold(BTreeMap::new(), |mut m, (t, c)| {
            *m.entry(t).or_insert(0) += c;
            m
        });
    Ok(summary)
}

impl ScanSummary {
    /// The version of the software that wrote the log, if stored.
    pub fn version(&self) -> Option<String> {
        self.info
            .as_ref()
            .map(|i| i.version.clone())
            .filter(|v| !v.is_empty())
    }

    /// The run's configuration (TOML), from the run info or else the attachment, if stored.
    pub fn config_toml(&self) -> Option<String> {
        self.info
            .as_ref()
            .map(|i| i.config_toml.clone())
            .filter(|c| !c.is_empty())
            .or_else(|| self.config_attachment.clone())
    }
}

impl Log {
    fn push(&mut self, m: Timed) {
        match m.payload {
            Payload::State(s) => self.states.push(s),
            Payload::Pose(_) => {}
            Payload::Command(c) => self.commands.push(c),
            Payload::Reference(r) => self.references.push(r),
            Payload::Event(e) => self.events.push(e),
            Payload::LoopStats(l) => self.loop_stats.push(l),
            Payload::Operator(a) => self.operator.push(a),
        }
    }

    fn finish(mut self, summary: ScanSummary) -> Self {
        self.version = summary.version();
        self.config_toml = summary.config_toml();
        self.topic_counts = summary.topic_counts;
        self.info = summary.info;
        self
    }
}

/// [`scan`] of the file at `path`: each message of a known topic is passed to `on_message` in
/// file order and dropped, so that memory does not grow with the file (one chunk record and one
/// record of it at a time, see [`CHUNK_LIMIT`] and [`RECORD_LIMIT`]).
pub fn scan_file(
    path: &Path,
    on_message: impl FnMut(Timed) -> Result<(), LogError>,
) -> Result<ScanSummary, LogError> {
    let file = std::fs::File::open(path).map_err(|e| LogError::io(path, "opening", e))?;
    scan(file, path, on_message)
}

/// The run info of the log at `path` (`None` if it has none), found without decoding its
/// chunks: the recorder writes it right after the first chunk. Stops reading there. Checks
/// little: a file this accepts may still fail [`scan`]; where this fails, the error is the one
/// [`scan`] gives.
pub fn read_run_info(path: &Path) -> Result<Option<RunInfo>, LogError> {
    let quick = || -> Result<Option<RunInfo>, ()> {
        let mut file = std::fs::File::open(path).map_err(drop)?;
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_emit_chunks(true)
                .with_record_length_limit(RECORD_LIMIT),
        );
        while let Some(event) = reader.next_event() {
            match event.map_err(drop)? {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = reader.insert(need.clamp(4096, 1 << 20));
                    let got = file.read(buf).map_err(drop)?;
                    reader.notify_read(got);
                }
                LinearReadEvent::Record { data, opcode } => match opcode {
                    op::METADATA => {
                        if let Ok(Record::Metadata(m)) = parse_record(opcode, data)
                            && m.name == METADATA_NAME
                        {
                            return Ok(Some(RunInfo::from_metadata(&m.metadata)));
                        }
                    }
                    op::DATA_END | op::FOOTER => return Ok(None),
                    _ => {}
                },
            }
        }
        Ok(None)
    };
    match quick() {
        Ok(info) => Ok(info),
        // The canonical error (or, should the whole scan succeed, its info).
        Err(()) => scan(
            std::fs::File::open(path).map_err(|e| LogError::io(path, "opening", e))?,
            path,
            |_| Ok(()),
        )
        .map(|summary| summary.info),
    }
}

/// Whether the log at `path` was finished, found from its two ends without reading what is
/// between: it starts with the MCAP magic and ends with a footer record and the magic, as a
/// recorder's file does once it has written its summary. [`LogError::Truncated`] if not (a
/// killed recorder's file, or one cut back after a write failure), [`LogError::Empty`] or
/// [`LogError::NotMcap`] as [`scan`] gives them. Checks nothing else: a file this accepts may
/// still fail [`scan`].
pub fn check_finished(path: &Path) -> Result<(), LogError> {
    use std::io::{Seek, SeekFrom};
    let mut file = std::fs::File::open(path).map_err(|e| LogError::io(path, "opening", e))?;
    let len = file
        .metadata()
        .map_err(|e| LogError::io(path, "reading", e))?
        .len();
    read_magic(&mut file, path)?;
    // Footer: opcode, length 20, summary start, summary offset start, summary CRC; then magic.
    const FOOTER_LEN: usize = 1 + 8 + 20;
    let mut tail = [0u8; FOOTER_LEN + MAGIC.len()];
    let tail_len = tail.len() as u64;
    let finished = len >= MAGIC.len() as u64 + tail_len && {
        file.seek(SeekFrom::Start(len - tail_len))
            .and_then(|_| file.read_exact(&mut tail))
            .map_err(|e| LogError::io(path, "reading", e))?;
        tail[0] == op::FOOTER
            && tail[1..9] == 20u64.to_le_bytes()
            && tail[FOOTER_LEN..] == MAGIC[..]
    };
    if finished {
        Ok(())
    } else {
        Err(LogError::Truncated {
            path: path.to_owned(),
            detail: format!("no footer at its end ({len} bytes)"),
        })
    }
}

/// Reads and decodes a whole log file.
pub fn read_log(path: &Path) -> Result<Log, LogError> {
    let file = std::fs::File::open(path).map_err(|e| LogError::io(path, "opening", e))?;
    let mut log = Log::default();
    let summary = scan(file, path, |m| {
        log.push(m);
        Ok(())
    })?;
    Ok(log.finish(summary))
}

/// Reads and decodes a log held in memory (`name` labels errors).
pub fn read_log_bytes(bytes: &[u8], name: &str) -> Result<Log, LogError> {
    let path = PathBuf::from(name);
    let mut log = Log::default();
    let summary = scan(bytes, &path, |m| {
        log.push(m);
        Ok(())
    })?;
    Ok(log.finish(summary))
}
