//! Reading a survey file whole, keeping every record so a stage can copy it through.

use super::{PROVENANCE, Record, SURVEY_METADATA, topics};
use crate::error::{Error, Result};
use crate::io::Input;
use crate::model::placed::Placed;
use crate::model::{PoseRecord, Station};
use mcap::records::{Record as McapRecord, op};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};

/// A channel as it stands in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

/// A message as it stands in the file; `channel` indexes [`SurveyFile::channels`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredMessage {
    pub channel: usize,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// A metadata record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetadataEntry {
    pub name: String,
    pub map: BTreeMap<String, String>,
}

/// One stage's entry in the provenance chain: written by every stage (and `capture`) as
/// a `stopgo.provenance` metadata record, read back by [`SurveyFile::provenance`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub stage: String,
    pub version: String,
    pub parameters: serde_json::Value,
    pub inputs: Vec<String>,
}

impl Provenance {
    /// This build's entry for `stage`.
    pub fn of(stage: &str, parameters: serde_json::Value, inputs: Vec<String>) -> Self {
        Provenance {
            stage: stage.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            parameters,
            inputs,
        }
    }

    /// The metadata record: the parameters and inputs as compact JSON text.
    pub fn record(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("stage".to_string(), self.stage.clone()),
            ("version".to_string(), self.version.clone()),
            ("parameters".to_string(), self.parameters.to_string()),
            (
                "inputs".to_string(),
                serde_json::Value::from(self.inputs.clone()).to_string(),
            ),
        ])
    }
}

/// A survey file in memory: every channel, message and metadata record, in file order.
#[derive(Debug, Clone, Default)]
pub struct SurveyFile {
    /// The file's name, for messages.
    pub source: String,
    pub channels: Vec<ChannelInfo>,
    pub messages: Vec<StoredMessage>,
    pub metadata: Vec<MetadataEntry>,
    /// Set when the file was cut short: what was read is kept, and this says where it ended.
    pub truncated: Option<String>,
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The most a record may claim to hold per byte of the file: zstd's own limit on its
/// compression ratio (a 128 KiB block in a 4-byte RLE block), so no real file exceeds it.
const MAX_EXPANSION: usize = 32 * 1024;

/// Every record of an MCAP file in order, chunks unpacked.
///
/// Two guards stand before the mcap crate's linear reader (0.26), each against one
/// corrupt length that would otherwise take the process down:
/// - its `ChunkFlattener` sets no limit on record lengths, so one flipped bit in a length
///   inside a compressed chunk makes it reserve exabytes and abort. The reader is driven
///   here with a limit from the file's size: a length beyond it is an error.
/// - inside an uncompressed chunk it subtracts each record's length from what the chunk
///   has left without checking that it fits: a record longer than its chunk underflows
///   that count (a panic where overflow checks are on, reading on past the chunk where
///   they are off; found by `make fuzz`). The file is read only up to the first such
///   chunk ([`sound_prefix`]).
///
/// The caller treats either as the file being cut there.
struct Records<'a> {
    bytes: &'a [u8],
    reader: mcap::sans_io::LinearReader,
    /// Why the file is read only to `bytes`' end, told once its records are read.
    cut: Option<String>,
}

impl<'a> Records<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        let limit = bytes.len().saturating_mul(MAX_EXPANSION).max(1 << 20);
        let (sound, cut) = sound_prefix(bytes);
        Records {
            bytes: &bytes[..sound],
            reader: mcap::sans_io::LinearReader::new_with_options(
                mcap::sans_io::LinearReaderOptions::default()
                    .with_skip_end_magic(true)
                    .with_record_length_limit(limit),
            ),
            cut,
        }
    }
}

impl Iterator for Records<'_> {
    type Item = std::result::Result<McapRecord<'static>, String>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::sans_io::LinearReadEvent;
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    if self.bytes.is_empty() {
                        if let Some(cut) = self.cut.take() {
                            return Some(Err(cut));
                        }
                    }
                    let n = need.min(self.bytes.len());
                    self.reader.insert(n).copy_from_slice(&self.bytes[..n]);
                    self.reader.notify_read(n);
                    self.bytes = &self.bytes[n..];
                }
                Ok(LinearReadEvent::Record { opcode, .. }) if !USED_OPCODES.contains(&opcode) => {}
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    return Some(
                        mcap::parse_record(opcode, data)
                            .map(|r| r.into_owned())
                            .map_err(|e| e.to_string()),
                    );
                }
                Err(e) => return Some(Err(self.cut.take().unwrap_or_else(|| e.to_string()))),
            }
        }
        self.cut.take().map(Err)
    }
}

/// The records a survey is read from; all others are skipped unparsed, because the
/// mcap crate's parser panics on some of them when they are corrupt (an attachment shorter
/// than its own header: `read.rs:176` slices out of range; found by `make fuzz`).
const USED_OPCODES: [u8; 6] = [
    op::FOOTER,
    op::SCHEMA,
    op::CHANNEL,
    op::MESSAGE,
    op::METADATA,
    op::DATA_END,
];

/// The little-endian u64 at `at`, if the bytes hold it.
fn le_u64(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(
        bytes.get(at..at.checked_add(8)?)?.try_into().ok()?,
    ))
}

/// How many leading bytes of an MCAP file hold no uncompressed chunk with a record longer
/// than the chunk itself, and, when that is not the whole file, why. Only the top-level
/// records are walked; one that runs past the file ends the walk (the reader reports it as
/// a cut), after its part in the file is checked if it is a chunk: the reader streams a
/// chunk's records before the whole chunk is there.
fn sound_prefix(bytes: &[u8]) -> (usize, Option<String>) {
    let mut at = MAGIC.len();
    while let (Some(&opcode), Some(len)) = (bytes.get(at), le_u64(bytes, at + 1)) {
        let body = at + 9;
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| body.checked_add(l))
            .filter(|&end| end <= bytes.len());
        if opcode == op::CHUNK {
            let present = &bytes[body.min(bytes.len())..end.unwrap_or(bytes.len())];
            if let Some(why) = unsound_chunk(present) {
                return (at, Some(format!("the chunk at byte {at} {why}")));
            }
        }
        match end {
            Some(end) => at = end,
            None => break,
        }
    }
    (bytes.len(), None)
}

/// Why an uncompressed chunk cannot be read record by record, if it cannot: a record in
/// it runs past the end its header declares. `body` may be cut short: what is missing is
/// the reader's to report. A compressed chunk's records are checked by the reader after
/// decompression.
fn unsound_chunk(body: &[u8]) -> Option<String> {
    // Start and end time, uncompressed size (8 bytes each), CRC (4), then the compression's
    // name (a u32 length and its bytes): an empty name is no compression.
    if body.get(28..32)? != [0; 4] {
        return None;
    }
    let declared = le_u64(body, 32)?;
    let records = body.get(40..)?;
    let mut at = 0u64;
    while at < declared {
        let left = declared - at;
        let Ok(offset) = usize::try_from(at) else {
            return None;
        };
        if left < 9 {
            return Some(format!(
                "ends inside the header of its record at byte {at} of its records"
            ));
        }
        let len = le_u64(records, offset + 1)?;
        if len > left - 9 {
            return Some(format!(
                "holds a record of {len} bytes at byte {at} of its records, past the chunk's {declared} bytes"
            ));
        }
        at += 9 + len;
    }
    None
}

impl SurveyFile {
    /// A survey with nothing in it, for stages that start from raw logs.
    pub fn empty(source: impl Into<String>) -> Self {
        SurveyFile {
            source: source.into(),
            ..SurveyFile::default()
        }
    }

    /// Reads a survey from a file or standard input.
    ///
    /// # Errors
    /// When the input cannot be read or is not an MCAP file. A file cut short is not an
    /// error: every complete message before the cut is kept and [`Self::truncated`] is set.
    pub fn read(input: &Input) -> Result<Self> {
        let bytes = input.read_all()?;
        Self::from_bytes(input.name(), &bytes)
    }

    /// Parses a survey from bytes; `source` names it in messages.
    pub fn from_bytes(source: impl Into<String>, bytes: &[u8]) -> Result<Self> {
        let source = source.into();
        if !bytes.starts_with(MAGIC) {
            let what = if bytes.is_empty() {
                "an empty file".to_string()
            } else {
                "no MCAP magic bytes at the start".to_string()
            };
            return Err(Error::file(
                &source,
                format!("not an MCAP survey file ({what}); make one with `stopgo ingest`"),
            ));
        }
        let mut file = SurveyFile::empty(source);
        let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
        let mut channel_index: HashMap<u16, usize> = HashMap::new();
        let mut finished = false;
        for record in Records::new(bytes) {
            let record = match record {
                Ok(r) => r,
                Err(e) => {
                    file.truncated = Some(format!(
                        "cut short after {} messages ({e})",
                        file.messages.len()
                    ));
                    break;
                }
            };
            match record {
                McapRecord::Schema { header, data } => {
                    schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
                }
                McapRecord::Channel(c) => file.add_channel(c, &schemas, &mut channel_index)?,
                McapRecord::Message { header, data } => {
                    let channel =
                        *channel_index
                            .get(&header.channel_id)
                            .ok_or_else(|| Error::Record {
                                path: file.source.clone(),
                                channel: format!("channel id {}", header.channel_id),
                                record: file.messages.len() as u64,
                                message: "message before its channel was defined".into(),
                            })?;
                    file.messages.push(StoredMessage {
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: data.into_owned(),
                    });
                }
                McapRecord::Metadata(m) => file.metadata.push(MetadataEntry {
                    name: m.name,
                    map: m.metadata,
                }),
                McapRecord::DataEnd(_) | McapRecord::Footer(_) => finished = true,
                _ => {}
            }
        }
        if file.truncated.is_none() && !finished {
            file.truncated = Some(format!(
                "ends without its closing records after {} messages (recording interrupted?)",
                file.messages.len()
            ));
        }
        if file.truncated.is_none() && !bytes.ends_with(MAGIC) {
            file.truncated = Some("ends without MCAP's closing magic bytes (cut short?)".into());
        }
        Ok(file)
    }

    /// A channel record, its schema looked up, unless the summary section repeats it.
    fn add_channel(
        &mut self,
        c: mcap::records::Channel,
        schemas: &HashMap<u16, (String, String, Vec<u8>)>,
        channel_index: &mut HashMap<u16, usize>,
    ) -> Result<()> {
        if channel_index.contains_key(&c.id) {
            return Ok(()); // repeated in the summary section
        }
        let (schema_name, schema_encoding, schema_data) = if c.schema_id == 0 {
            (String::new(), String::new(), Vec::new())
        } else {
            schemas.get(&c.schema_id).cloned().ok_or_else(|| {
                Error::file(
                    &self.source,
                    format!(
                        "channel {} names schema {}, which was not defined before it",
                        c.topic, c.schema_id
                    ),
                )
            })?
        };
        channel_index.insert(c.id, self.channels.len());
        self.channels.push(ChannelInfo {
            topic: c.topic,
            schema_name,
            schema_encoding,
            schema_data,
            message_encoding: c.message_encoding,
            metadata: c.metadata,
        });
        Ok(())
    }

    /// The channels on `topic` (normally one) by index.
    fn channels_on(&self, topic: &str) -> Vec<usize> {
        (0..self.channels.len())
            .filter(|&i| self.channels[i].topic == topic)
            .collect()
    }

    /// Whether the file has a channel on `topic`.
    pub fn has_topic(&self, topic: &str) -> bool {
        self.channels.iter().any(|c| c.topic == topic)
    }

    /// The topics under a prefix such as `/gnss/`, sorted.
    pub fn topics_under(&self, prefix: &str) -> Vec<String> {
        let mut t: Vec<String> = self
            .channels
            .iter()
            .filter(|c| c.topic.starts_with(prefix))
            .map(|c| c.topic.clone())
            .collect();
        t.sort();
        t.dedup();
        t
    }

    /// Decodes every message on `topic` as `T`, in file order.
    ///
    /// # Errors
    /// When the channel's schema or encoding is not `T`'s, or a message does not fit it;
    /// the error names the file, channel and record index.
    pub fn decode<T: Record>(&self, topic: &str) -> Result<Vec<T>> {
        let channels = self.channels_on(topic);
        for &c in &channels {
            let info = &self.channels[c];
            if info.schema_name != T::SCHEMA || info.message_encoding != super::MESSAGE_ENCODING {
                return Err(Error::file(
                    &self.source,
                    format!(
                        "channel {topic} has schema '{}' in '{}', expected '{}' in '{}'",
                        info.schema_name,
                        info.message_encoding,
                        T::SCHEMA,
                        super::MESSAGE_ENCODING
                    ),
                ));
            }
        }
        let mut out = Vec::new();
        let mut index = 0u64;
        for m in &self.messages {
            if !channels.contains(&m.channel) {
                continue;
            }
            let value = serde_json::from_slice::<T>(&m.data).map_err(|e| Error::Record {
                path: self.source.clone(),
                channel: topic.to_string(),
                record: index,
                message: format!("does not fit schema {}: {e}", T::SCHEMA),
            })?;
            out.push(value);
            index += 1;
        }
        Ok(out)
    }

    /// Decodes every fix channel: antenna name → fixes.
    pub fn gnss(&self) -> Result<BTreeMap<String, Vec<crate::model::GnssFix>>> {
        self.topics_under(topics::GNSS_PREFIX)
            .into_iter()
            // `/gnss/<antenna>` only: sub-topics such as `/gnss/<antenna>/heading` differ.
            .filter(|t| !t[topics::GNSS_PREFIX.len()..].contains('/'))
            .map(|t| {
                let fixes = self.decode(&t)?;
                Ok((t[topics::GNSS_PREFIX.len()..].to_string(), fixes))
            })
            .collect()
    }

    /// Number of messages on each channel index.
    pub fn message_counts(&self) -> Vec<u64> {
        let mut n = vec![0u64; self.channels.len()];
        for m in &self.messages {
            n[m.channel] += 1;
        }
        n
    }

    /// The provenance chain, oldest stage first.
    pub fn provenance(&self) -> Result<Vec<Provenance>> {
        self.metadata
            .iter()
            .filter(|m| m.name == PROVENANCE)
            .enumerate()
            .map(|(i, m)| {
                let field = |k: &str| m.map.get(k).cloned().unwrap_or_default();
                let parse = |k: &str| -> Result<serde_json::Value> {
                    serde_json::from_str(&field(k)).map_err(|e| Error::Record {
                        path: self.source.clone(),
                        channel: format!("metadata {PROVENANCE}"),
                        record: i as u64,
                        message: format!("`{k}` is not JSON: {e}"),
                    })
                };
                let inputs =
                    serde_json::from_value(parse("inputs")?).map_err(|e| Error::Record {
                        path: self.source.clone(),
                        channel: format!("metadata {PROVENANCE}"),
                        record: i as u64,
                        message: format!("`inputs` is not a list of file names: {e}"),
                    })?;
                Ok(Provenance {
                    stage: field("stage"),
                    version: field("version"),
                    parameters: parse("parameters")?,
                    inputs,
                })
            })
            .collect()
    }

    /// Survey-wide facts: every `stopgo.survey` record merged, later ones winning.
    pub fn survey_metadata(&self) -> BTreeMap<String, String> {
        let mut out = BTreeMap::new();
        for m in self.metadata.iter().filter(|m| m.name == SURVEY_METADATA) {
            out.extend(m.map.clone());
        }
        out
    }

    /// The survey's CRS, `None` while it is in a local frame.
    pub fn crs(&self) -> Option<String> {
        self.survey_metadata()
            .get("crs")
            .filter(|c| !c.is_empty() && c.as_str() != "local")
            .cloned()
    }

    /// The survey in its final frame: `/stations` and `/poses`; the CRS from the survey
    /// record or the poses' frame.
    pub fn placed(&self) -> Result<Placed> {
        if !self.has_topic(topics::POSES) {
            return Err(Error::file(
                &self.source,
                "no /poses channel; run `stopgo adjust` (and `stopgo georef`) first",
            ));
        }
        let stations: Vec<Station> = self.decode(topics::STATIONS)?;
        let (poses, others): (Vec<PoseRecord>, Vec<PoseRecord>) = self
            .decode::<PoseRecord>(topics::POSES)?
            .into_iter()
            .partition(|p| p.block == 0);
        let frames: std::collections::BTreeSet<&str> =
            poses.iter().map(|p| p.frame_id.as_str()).collect();
        if frames.len() > 1 {
            return Err(Error::file(
                &self.source,
                format!("/poses mixes frames {frames:?}; expected one"),
            ));
        }
        let crs = self.crs().or_else(|| {
            frames
                .first()
                .filter(|f| **f != "local")
                .map(|f| f.to_string())
        });
        let unplaced = stations
            .iter()
            .filter(|s| !poses.iter().chain(&others).any(|p| p.station == s.id))
            .map(|s| s.name.clone())
            .collect();
        Ok(Placed {
            stations,
            poses,
            crs,
            unplaced,
            other_blocks: others.into_iter().map(|p| p.name).collect(),
        })
    }
}
