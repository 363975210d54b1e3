//! ROS 1 bags (format 2.0), the way most robot logs of the last decade were recorded:
//! the scans (`sensor_msgs/LaserScan`), fixes (`sensor_msgs/NavSatFix`) and odometry
//! (`nav_msgs/Odometry`, or `/tf` as `tf2_msgs/TFMessage` / `tf/tfMessage` from `odom`
//! to `base_link` / `base_footprint`) in them; messages of other types are counted by
//! topic. [`super::ros`] decodes the messages.
//!
//! The file is read linearly, record by record (bag header, chunks, the connection and
//! message-data records inside them), not through the index at its end: a bag whose
//! recorder was killed has no index, and every message before the cut is still sound, so
//! it is kept with a warning. Uncompressed chunks are read; bz2 and lz4 chunks are refused
//! with a clear error (no well-kept pure-Rust bz2 crate is among our dependencies;
//! `rosbag decompress` makes such a bag readable).
//!
//! A message's time is its header stamp, or the bag's receive time when the stamp is 0.

use super::ros::{Decodable, MessageType, Reader};
use crate::error::{Error, Result};
use crate::model::{GnssFix, Odometry, Scan};
use std::collections::{BTreeMap, HashMap};

/// The first line of every bag of format 2.0.
pub const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

const OP_MESSAGE: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_INDEX: u8 = 0x04;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;

/// A connection record: one topic with its message type and definition.
#[derive(Debug, Clone, PartialEq)]
pub struct Connection {
    pub id: u32,
    pub topic: String,
    /// `sensor_msgs/LaserScan`, …
    pub message_type: String,
    pub md5sum: String,
    /// The full `.msg` text the recorder stored.
    pub message_definition: String,
}

/// What a bag held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Bag {
    pub connections: Vec<Connection>,
    pub scans: Vec<Scan>,
    pub fixes: Vec<GnssFix>,
    pub odometry: Vec<Odometry>,
    /// Messages of types we do not decode, by topic.
    pub ignored: BTreeMap<String, u64>,
    /// Valid messages without usable data (a NavSatFix without position), by reason.
    pub dropped: BTreeMap<String, u64>,
    /// Undecodable messages skipped in lenient mode, by reason.
    pub skipped: BTreeMap<String, u64>,
    /// Set when the bag was cut short: where, and what was kept.
    pub truncated: Option<String>,
}

/// One record: its header fields and data (shorter than declared if the file is cut).
struct RawRecord<'a> {
    fields: HashMap<&'a str, &'a [u8]>,
    data: &'a [u8],
    /// The data ended before its declared length.
    cut: bool,
    /// Offset of the data.
    data_at: usize,
    next: usize,
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

/// The `name=value` fields of a record header (`at` is its file offset, for messages).
fn header_fields(header: &[u8], at: usize) -> std::result::Result<HashMap<&str, &[u8]>, String> {
    let mut fields = HashMap::new();
    let mut i = 0;
    while i < header.len() {
        let n = le_u32(header, i)
            .map(|n| n as usize)
            .ok_or_else(|| format!("a header field length at byte {}", at + i))?;
        let field = header
            .get(i + 4..i + 4 + n)
            .ok_or_else(|| format!("a header field of {n} bytes at byte {}", at + i))?;
        let eq = field
            .iter()
            .position(|&c| c == b'=')
            .ok_or_else(|| format!("a `name=value` header field at byte {}", at + i))?;
        fields.insert(
            std::str::from_utf8(&field[..eq]).unwrap_or(""),
            &field[eq + 1..],
        );
        i += 4 + n;
    }
    Ok(fields)
}

/// The record at `pos`; `None` when not even its header is complete.
fn record(b: &[u8], pos: usize) -> Option<std::result::Result<RawRecord<'_>, String>> {
    let header_len = le_u32(b, pos)? as usize;
    let header = b.get(pos + 4..(pos + 4).checked_add(header_len)?)?;
    let fields = match header_fields(header, pos + 4) {
        Ok(f) => f,
        Err(e) => return Some(Err(e)),
    };
    let data_at = pos + 4 + header_len;
    let data_len = le_u32(b, data_at)? as usize;
    let start = data_at + 4;
    let end = start.saturating_add(data_len);
    let cut = end > b.len();
    Some(Ok(RawRecord {
        fields,
        data: &b[start.min(b.len())..end.min(b.len())],
        cut,
        data_at: start,
        next: end,
    }))
}

impl RawRecord<'_> {
    fn op(&self) -> Option<u8> {
        self.fields.get("op").and_then(|v| v.first().copied())
    }

    fn u32(&self, name: &str) -> Option<u32> {
        le_u32(self.fields.get(name)?, 0)
    }

    fn u64(&self, name: &str) -> Option<u64> {
        let v = self.fields.get(name)?;
        Some(u64::from(le_u32(v, 0)?) | u64::from(le_u32(v, 4)?) << 32)
    }

    fn text(&self, name: &str) -> String {
        self.fields
            .get(name)
            .map(|v| String::from_utf8_lossy(v).into_owned())
            .unwrap_or_default()
    }

    /// `time` fields are (sec, nsec) as two u32.
    fn time_ns(&self) -> u64 {
        self.u64("time").map_or(0, |t| {
            (t & 0xffff_ffff) * 1_000_000_000 + (t >> 32).min(999_999_999)
        })
    }
}

/// Reads a bag from memory. `lenient` skips undecodable messages and counts them.
///
/// # Errors
/// Not a bag; a chunk compressed otherwise than with lz4 or bz2, or whose data does not
/// decompress to its declared size; a connection record without topic or type; a message on
/// an undefined connection or one that does not fit its type (unless lenient). A bag cut
/// short is no error: see [`Bag::truncated`].
pub fn read(name: &str, bytes: &[u8], lenient: bool) -> Result<Bag> {
    if !bytes.starts_with(MAGIC) {
        return Err(Error::file(
            name,
            "not a ROS bag of format 2.0 (no `#ROSBAG V2.0` line)",
        ));
    }
    let mut reader = BagReader {
        name,
        lenient,
        bag: Bag::default(),
        connections: HashMap::new(),
        messages: 0,
    };
    let mut pos = MAGIC.len();
    let mut index_pos = None;
    let mut seen_index = false;
    let mut chunks = 0u64;
    while pos < bytes.len() {
        let Some(rec) = record(bytes, pos) else {
            reader.cut(pos, "a record header");
            break;
        };
        let mut rec = rec.map_err(|e| Error::file(name, format!("expected {e}, found garbage")))?;
        if rec.op() == Some(OP_INDEX) {
            // Some recorders (the 2010 demo bag among them) wrote a wrong data length for
            // index records; ROS's own reader goes by `count` entries of (time, offset),
            // 12 bytes each, and so do we.
            let n = rec.u32("count").unwrap_or(0) as usize;
            rec.next = rec.data_at + 12 * n;
            rec.cut = rec.next > bytes.len();
        }
        match rec.op() {
            Some(OP_BAG_HEADER) => index_pos = rec.u64("index_pos"),
            Some(OP_CHUNK) => {
                chunks += 1;
                reader.chunk(&rec, pos)?;
            }
            Some(OP_CONNECTION | OP_MESSAGE) => reader.inner(&rec)?,
            Some(OP_INDEX | OP_CHUNK_INFO) => seen_index = true,
            other => {
                return Err(Error::file(
                    name,
                    format!("expected a bag record op code, found {other:?} at byte {pos}"),
                ));
            }
        }
        if rec.cut {
            if reader.bag.truncated.is_none() {
                reader.cut(pos, "a record's data");
            }
            break;
        }
        pos = rec.next;
    }
    if reader.bag.truncated.is_none()
        && chunks > 0
        && (!seen_index || index_pos.is_some_and(|i| i as usize >= bytes.len()))
    {
        reader.bag.truncated = Some(format!(
            "the bag has no index (recording interrupted?); read linearly, kept {} messages",
            reader.messages
        ));
    }
    Ok(reader.bag)
}

struct BagReader<'n> {
    name: &'n str,
    lenient: bool,
    bag: Bag,
    connections: HashMap<u32, (String, Option<MessageType>)>,
    messages: u64,
}

impl BagReader<'_> {
    fn cut(&mut self, pos: usize, what: &str) {
        self.bag.truncated = Some(format!(
            "the bag ends inside {what} at byte {pos} (file cut short); kept the {} messages before the cut",
            self.messages
        ));
    }

    /// The records of a chunk (of an uncompressed chunk cut short: those complete), its
    /// data as `rosbag record` wrote it: as it is, or compressed with `--lz4` (an LZ4
    /// frame) or `--bz2`.
    fn chunk(&mut self, rec: &RawRecord, pos: usize) -> Result<()> {
        let compression = rec.text("compression");
        let inflated;
        let data = match compression.as_str() {
            "none" => rec.data,
            "lz4" | "bz2" => {
                inflated = self.decompressed(rec, pos, &compression)?;
                &inflated[..]
            }
            other => {
                return Err(Error::file(
                    self.name,
                    format!(
                        "chunk at byte {pos} is {other}-compressed; stopgo reads chunks stored as \
                         they are, lz4 and bz2"
                    ),
                ));
            }
        };
        let mut at = 0;
        while at < data.len() {
            match record(data, at) {
                Some(Ok(inner)) if !inner.cut => {
                    self.inner(&inner)?;
                    at = inner.next;
                }
                Some(Err(e)) => {
                    return Err(Error::file(
                        self.name,
                        format!("chunk at byte {pos}: expected {e}, found garbage"),
                    ));
                }
                // An incomplete record can only be the end of a cut chunk.
                _ => {
                    self.cut(pos, "a chunk");
                    return Ok(());
                }
            }
        }
        // A compressed chunk cut short may end at a record's end all the same.
        if rec.cut {
            self.cut(pos, "a chunk");
        }
        Ok(())
    }

    /// A compressed chunk's data, which must come to the `size` its header declares: no
    /// more is read (a damaged chunk cannot make the reader allocate what it claims). Of a
    /// chunk cut short, what decompresses: its complete records are kept.
    fn decompressed(&self, rec: &RawRecord, pos: usize, compression: &str) -> Result<Vec<u8>> {
        use std::io::Read;
        let size = rec.u32("size").ok_or_else(|| {
            Error::file(
                self.name,
                format!("chunk at byte {pos}: expected its size field"),
            )
        })? as usize;
        let reader: Box<dyn Read> = if compression == "lz4" {
            Box::new(lz4_flex::frame::FrameDecoder::new(rec.data))
        } else {
            Box::new(bzip2::read::BzDecoder::new(rec.data))
        };
        let mut out = Vec::with_capacity(size.min(64 << 20));
        let read = reader.take(size as u64 + 1).read_to_end(&mut out);
        if rec.cut {
            return Ok(out);
        }
        read.map_err(|e| {
            Error::file(
                self.name,
                format!("chunk at byte {pos}: {compression} data that does not decompress ({e})"),
            )
        })?;
        if out.len() != size {
            return Err(Error::file(
                self.name,
                format!(
                    "chunk at byte {pos}: expected {size} bytes of {compression}-compressed records, \
                     found {}{}",
                    out.len().min(size),
                    if out.len() > size { " and more" } else { "" }
                ),
            ));
        }
        Ok(out)
    }

    /// A connection or message-data record.
    fn inner(&mut self, rec: &RawRecord) -> Result<()> {
        match rec.op() {
            Some(OP_CONNECTION) => self.connection(rec),
            Some(OP_MESSAGE) => self.message(rec),
            // Index records also sit between chunks; nothing else belongs in a chunk.
            _ => Ok(()),
        }
    }

    fn connection(&mut self, rec: &RawRecord) -> Result<()> {
        let id = rec
            .u32("conn")
            .ok_or_else(|| Error::file(self.name, "a connection record without `conn`"))?;
        if self.connections.contains_key(&id) {
            return Ok(()); // repeated in the index section
        }
        // The data is a header of its own: topic, type, md5sum, message_definition, ….
        let conn = RawRecord {
            fields: header_fields(rec.data, 0).map_err(|e| {
                Error::file(
                    self.name,
                    format!("connection {id}: expected {e}, found garbage"),
                )
            })?,
            data: &[],
            cut: false,
            data_at: 0,
            next: 0,
        };
        let topic = rec.text("topic");
        let message_type = conn.text("type");
        if topic.is_empty() || message_type.is_empty() {
            return Err(Error::file(
                self.name,
                format!("connection {id}: expected a topic and a type, found none"),
            ));
        }
        self.connections
            .insert(id, (topic.clone(), MessageType::from_name(&message_type)));
        self.bag.connections.push(Connection {
            id,
            topic,
            message_type,
            md5sum: conn.text("md5sum"),
            message_definition: conn.text("message_definition"),
        });
        Ok(())
    }

    fn message(&mut self, rec: &RawRecord) -> Result<()> {
        let index = self.messages;
        self.messages += 1;
        let conn = rec.u32("conn").unwrap_or(u32::MAX);
        let Some((topic, kind)) = self.connections.get(&conn).cloned() else {
            return Err(Error::Record {
                path: self.name.into(),
                channel: format!("connection {conn}"),
                record: index,
                message: "message before its connection record".into(),
            });
        };
        let Some(kind) = kind else {
            *self.bag.ignored.entry(topic).or_default() += 1;
            return Ok(());
        };
        let received = rec.time_ns();
        let stamp = |s: u64| if s == 0 { received } else { s };
        match kind.decode(&mut Reader::ros1(rec.data)) {
            Ok(Decodable::Scan(mut s)) => {
                s.stamp_ns = stamp(s.stamp_ns);
                self.bag.scans.push(s);
            }
            Ok(Decodable::Fix(Some(mut f))) => {
                f.stamp_ns = stamp(f.stamp_ns);
                self.bag.fixes.push(f);
            }
            Ok(Decodable::Fix(None)) => {
                *self
                    .bag
                    .dropped
                    .entry("NavSatFix without position".into())
                    .or_default() += 1;
            }
            Ok(Decodable::Odometry(o)) => {
                self.bag.odometry.extend(o.into_iter().map(|o| Odometry {
                    stamp_ns: stamp(o.stamp_ns),
                    ..o
                }))
            }
            Err(_) if self.lenient => {
                *self
                    .bag
                    .skipped
                    .entry(format!("undecodable {kind:?}"))
                    .or_default() += 1;
            }
            Err(e) => {
                return Err(Error::Record {
                    path: self.name.into(),
                    channel: topic,
                    record: index,
                    message: format!("expected {e}"),
                });
            }
        }
        Ok(())
    }
}
