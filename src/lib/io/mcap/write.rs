//! Writing survey files: channels registered by topic, JSON messages, zstd chunks.

use super::{ChannelInfo, MESSAGE_ENCODING, Record, SCHEMA_ENCODING, schema};
use crate::error::{Error, Result};
use std::collections::{BTreeMap, HashMap};
use std::io::{Cursor, Seek, Write};

/// Writes a survey file. Into memory by default, so output can be renamed into place
/// or sent to a pipe whole; any seekable writer for streaming recordings.
pub struct SurveyWriter<W: Write + Seek = Cursor<Vec<u8>>> {
    writer: mcap::Writer<W>,
    channels: HashMap<String, u16>,
    sequences: HashMap<u16, u32>,
}

/// Chunk size for surveys written whole: large enough to compress well.
const CHUNK_BYTES: u64 = 1 << 20;

fn mcap_error(e: mcap::McapError) -> Error {
    Error::library("mcap", e)
}

impl SurveyWriter {
    /// A writer into memory.
    pub fn new() -> Result<Self> {
        Self::with_chunk_size(Cursor::new(Vec::new()), CHUNK_BYTES)
    }

    /// Finishes the file and returns its bytes.
    pub fn into_bytes(mut self) -> Result<Vec<u8>> {
        self.writer.finish().map_err(mcap_error)?;
        Ok(self.writer.into_inner().into_inner())
    }
}

impl<W: Write + Seek> SurveyWriter<W> {
    /// A writer with a chosen chunk size: a recording in the field uses small chunks so a
    /// cut cable loses little.
    pub fn with_chunk_size(w: W, chunk_bytes: u64) -> Result<Self> {
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(chunk_bytes))
            .library(format!("stopgo {}", env!("CARGO_PKG_VERSION")))
            .create(w)
            .map_err(mcap_error)?;
        Ok(SurveyWriter {
            writer,
            channels: HashMap::new(),
            sequences: HashMap::new(),
        })
    }

    /// The channel id of `topic`, registering it with our schema `schema_name` on first use.
    pub fn channel(&mut self, topic: &str, schema_name: &str) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let def = schema(schema_name)
            .ok_or_else(|| Error::library("schemas", format!("no schema named {schema_name}")))?;
        let info = ChannelInfo {
            topic: topic.to_string(),
            schema_name: def.name.to_string(),
            schema_encoding: SCHEMA_ENCODING.to_string(),
            schema_data: def.text.as_bytes().to_vec(),
            message_encoding: MESSAGE_ENCODING.to_string(),
            metadata: BTreeMap::new(),
        };
        self.copy_channel(&info)
    }

    /// Registers a channel exactly as another file had it (any schema), for copying through.
    pub fn copy_channel(&mut self, info: &ChannelInfo) -> Result<u16> {
        if let Some(&id) = self.channels.get(&info.topic) {
            return Ok(id);
        }
        let schema_id = if info.schema_name.is_empty() && info.schema_data.is_empty() {
            0
        } else {
            self.writer
                .add_schema(&info.schema_name, &info.schema_encoding, &info.schema_data)
                .map_err(mcap_error)?
        };
        let id = self
            .writer
            .add_channel(
                schema_id,
                &info.topic,
                &info.message_encoding,
                &info.metadata,
            )
            .map_err(mcap_error)?;
        self.channels.insert(info.topic.clone(), id);
        Ok(id)
    }

    /// Writes a message's bytes to a registered channel.
    pub fn write_raw(
        &mut self,
        channel: u16,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<()> {
        let seq = self.sequences.entry(channel).or_insert(0);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time,
            publish_time,
        };
        *seq += 1;
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(mcap_error)
    }

    /// Serialises and writes a record on `topic`.
    pub fn write<T: Record>(&mut self, topic: &str, record: &T) -> Result<()> {
        let channel = self.channel(topic, T::SCHEMA)?;
        let data = serde_json::to_vec(record).map_err(|e| {
            Error::library("serde_json", format!("cannot serialise {}: {e}", T::SCHEMA))
        })?;
        let t = record.log_time();
        self.write_raw(channel, t, t, &data)
    }

    /// Appends a metadata record.
    pub fn metadata(&mut self, name: &str, map: BTreeMap<String, String>) -> Result<()> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: map,
            })
            .map_err(mcap_error)
    }

    /// Pushes buffered messages out as a chunk, so they survive a crash.
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush().map_err(mcap_error)
    }

    /// Writes the summary and closing records.
    pub fn finish(&mut self) -> Result<()> {
        self.writer.finish().map(|_| ()).map_err(mcap_error)
    }
}
