//! An MCAP file writer (https://mcap.dev/spec): the records of the MCAP format, a chunk at a
//! time. A message is appended to the open chunk's buffer (its record framing and index
//! entry are a few stores), and a full chunk is compressed with zstd in one call, on a thread
//! of its own while the next chunks fill (two at most in flight).
//! The `mcap` crate's writer streams every field of every record through the compressor,
//! seven small writes a message, which cost more than the compression itself at 1,000 robots
//! (5.7 million messages a run); the `mcap` crate reads these files (replay and the tests).
//!
//! Layout written: magic, Header, the data section (Schema and Channel records, Metadata,
//! Attachments, then Chunks each followed by its Message Index records), Data End (with the
//! data section's CRC), the summary (Schemas, Channels, Statistics, Chunk Indexes,
//! Attachment Indexes, Metadata Indexes), the Summary Offsets, Footer (with the summary's
//! CRC), magic. Every chunk carries its uncompressed CRC.

use std::collections::BTreeMap;
use std::io::{self, Write};

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// How large a chunk grows (uncompressed) before it is written: `per_channel` bytes a
/// channel, within `min..=max`. The writer holds, until the file is closed, a chunk index
/// with an offset for every channel in the chunk, so bytes a channel bound that memory to
/// (file size / per_channel) offsets whatever the channels; `min` keeps a small run in
/// several chunks, compressed while it goes on rather than all at its end.
#[derive(Clone, Copy, Debug)]
pub struct ChunkSize {
    pub per_channel: usize,
    pub min: usize,
    pub max: usize,
}

impl ChunkSize {
    fn of(&self, channels: usize) -> usize {
        self.per_channel
            .saturating_mul(channels)
            .clamp(self.min, self.max)
    }
}

/// Little-endian record fields appended to a buffer.
trait Put {
    fn u16(&mut self, x: u16);
    fn u32(&mut self, x: u32);
    fn u64(&mut self, x: u64);
    /// a string: u32 length, bytes
    fn str(&mut self, s: &str);
    /// a record: opcode, u64 length, body
    fn record(&mut self, opcode: u8, body: &[u8]);
}

impl Put for Vec<u8> {
    fn u16(&mut self, x: u16) {
        self.extend_from_slice(&x.to_le_bytes());
    }
    fn u32(&mut self, x: u32) {
        self.extend_from_slice(&x.to_le_bytes());
    }
    fn u64(&mut self, x: u64) {
        self.extend_from_slice(&x.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.extend_from_slice(s.as_bytes());
    }
    fn record(&mut self, opcode: u8, body: &[u8]) {
        self.push(opcode);
        self.u64(body.len() as u64);
        self.extend_from_slice(body);
    }
}

/// A map of strings: u32 byte length, then key and value strings.
fn string_map(b: &mut Vec<u8>, map: &BTreeMap<String, String>) {
    let len: usize = map.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
    b.u32(len as u32);
    for (k, v) in map {
        b.str(k);
        b.str(v);
    }
}

struct Schema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct Channel {
    schema: u16,
    topic: String,
    encoding: String,
}

/// The Chunk Index of a chunk written, without its compression (always zstd).
struct ChunkIndex {
    start: u64,
    end: u64,
    offset: u64,
    length: u64,
    message_indexes: Vec<(u16, u64)>,
    message_index_length: u64,
    compressed: u64,
    uncompressed: u64,
}

/// The chunk being filled: its records, uncompressed, and each channel's index entries
/// (log time, offset in the records).
#[derive(Default)]
struct OpenChunk {
    records: Vec<u8>,
    bounds: Option<(u64, u64)>,
    index: Vec<Vec<(u64, u64)>>,
}

/// A file being written: every record through [`McapWriter::put`], so that `pos` and the data
/// section's CRC follow every byte.
pub struct McapWriter<W: Write> {
    w: W,
    pos: u64,
    crc: crc32fast::Hasher,
    size: ChunkSize,
    zstd: Compressing,
    /// the chunks being compressed, oldest first: their bounds and indexes (their records
    /// are the worker's); at most [`IN_FLIGHT`]
    in_flight: std::collections::VecDeque<OpenChunk>,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    chunk: OpenChunk,
    chunks: Vec<ChunkIndex>,
    /// messages per channel (index: channel id - 1)
    counts: Vec<u64>,
    bounds: Option<(u64, u64)>,
    /// the Attachment Index and Metadata Index records' bodies, for the summary
    attachments: Vec<Vec<u8>>,
    metadata: Vec<Vec<u8>>,
}

impl<W: Write> McapWriter<W> {
    /// Starts the file: magic and Header (profile `profile`, library `library`); chunks of
    /// `chunk` uncompressed, compressed at zstd `level`.
    pub fn new(
        w: W,
        profile: &str,
        library: &str,
        chunk: ChunkSize,
        level: i32,
    ) -> io::Result<Self> {
        let mut m = McapWriter {
            w,
            pos: 0,
            crc: crc32fast::Hasher::new(),
            size: chunk,
            zstd: Compressing::start(level)?,
            in_flight: Default::default(),
            schemas: vec![],
            channels: vec![],
            chunk: OpenChunk::default(),
            chunks: vec![],
            counts: vec![],
            bounds: None,
            attachments: vec![],
            metadata: vec![],
        };
        m.put(MAGIC)?;
        let mut b = vec![];
        b.str(profile);
        b.str(library);
        m.put_record(op::HEADER, &b)?;
        Ok(m)
    }

    /// Bytes to the file, counted and in the data section's CRC.
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.w.write_all(bytes)?;
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }

    fn put_record(&mut self, opcode: u8, body: &[u8]) -> io::Result<()> {
        let mut b = Vec::with_capacity(9 + body.len());
        b.record(opcode, body);
        self.put(&b)
    }

    /// The id of the schema (name, encoding, data), written the first time it is seen.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let same = |s: &Schema| s.name == name && s.encoding == encoding && s.data == data;
        if let Some(i) = self.schemas.iter().position(same) {
            return Ok(i as u16 + 1);
        }
        let id = u16::try_from(self.schemas.len() + 1).map_err(|_| too_many("schemas"))?;
        self.schemas.push(Schema {
            name: name.into(),
            encoding: encoding.into(),
            data: data.to_vec(),
        });
        self.settle()?;
        let b = schema_body(id, &self.schemas[id as usize - 1]);
        self.put_record(op::SCHEMA, &b)?;
        Ok(id)
    }

    /// A new channel of schema `schema` (0: none) on `topic`, its messages in `encoding`.
    pub fn add_channel(&mut self, schema: u16, topic: &str, encoding: &str) -> io::Result<u16> {
        let id = u16::try_from(self.channels.len() + 1).map_err(|_| too_many("channels"))?;
        self.channels.push(Channel {
            schema,
            topic: topic.into(),
            encoding: encoding.into(),
        });
        self.counts.push(0);
        self.settle()?;
        let b = channel_body(id, &self.channels[id as usize - 1]);
        self.put_record(op::CHANNEL, &b)?;
        Ok(id)
    }

    /// A Metadata record named `name`.
    pub fn metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> io::Result<()> {
        self.settle()?;
        let mut b = vec![];
        b.str(name);
        string_map(&mut b, map);
        let offset = self.pos;
        self.put_record(op::METADATA, &b)?;
        let mut index = vec![];
        index.u64(offset);
        index.u64(self.pos - offset);
        index.str(name);
        self.metadata.push(index);
        Ok(())
    }

    /// An Attachment record (its CRC over its fields before the CRC).
    pub fn attach(
        &mut self,
        at: (u64, u64),
        name: &str,
        media: &str,
        data: &[u8],
    ) -> io::Result<()> {
        self.settle()?;
        let mut b = vec![];
        b.u64(at.0);
        b.u64(at.1);
        b.str(name);
        b.str(media);
        b.u64(data.len() as u64);
        b.extend_from_slice(data);
        let crc = crc32fast::hash(&b);
        b.u32(crc);
        let offset = self.pos;
        self.put_record(op::ATTACHMENT, &b)?;
        let mut index = vec![];
        for x in [offset, self.pos - offset, at.0, at.1, data.len() as u64] {
            index.u64(x);
        }
        index.str(name);
        index.str(media);
        self.attachments.push(index);
        Ok(())
    }

    /// A message on `channel` (an id [`add_channel`](Self::add_channel) gave), sequence `seq`,
    /// logged and published at `time` (ns).
    pub fn message(&mut self, channel: u16, seq: u32, time: u64, data: &[u8]) -> io::Result<()> {
        let slot = (channel as usize)
            .checked_sub(1)
            .filter(|&i| i < self.channels.len())
            .ok_or_else(|| io::Error::other(format!("MCAP: no channel {channel}")))?;
        let c = &mut self.chunk;
        if c.index.len() < self.channels.len() {
            c.index.resize(self.channels.len(), vec![]);
        }
        c.index[slot].push((time, c.records.len() as u64));
        widen(&mut c.bounds, time);
        let r = &mut c.records;
        r.push(op::MESSAGE);
        r.u64(22 + data.len() as u64);
        r.u16(channel);
        r.u32(seq);
        r.u64(time);
        r.u64(time);
        r.extend_from_slice(data);
        self.counts[slot] += 1;
        widen(&mut self.bounds, time);
        if c.records.len() >= self.size.of(self.channels.len()) {
            self.flush_chunk()?;
        }
        Ok(())
    }

    /// Hands the open chunk (if it holds anything) to the compressing thread, once fewer
    /// than [`IN_FLIGHT`] are there (the oldest written first): the next chunks fill while
    /// these are compressed.
    fn flush_chunk(&mut self) -> io::Result<()> {
        if self.chunk.bounds.is_none() {
            return Ok(());
        }
        if self.in_flight.len() >= IN_FLIGHT {
            self.write_in_flight()?;
        }
        let mut chunk = std::mem::take(&mut self.chunk);
        self.chunk.records = self.zstd.spare.pop().unwrap_or_default();
        let records = std::mem::take(&mut chunk.records);
        self.zstd.to.send(records).map_err(|_| worker_gone())?;
        self.in_flight.push_back(chunk);
        Ok(())
    }

    /// The open chunk and those being compressed written out: everything so far is in the
    /// file, in order.
    fn settle(&mut self) -> io::Result<()> {
        self.flush_chunk()?;
        while !self.in_flight.is_empty() {
            self.write_in_flight()?;
        }
        Ok(())
    }

    /// Writes the oldest chunk being compressed (if any), once compressed, and its Message
    /// Index records.
    fn write_in_flight(&mut self) -> io::Result<()> {
        let Some(chunk) = self.in_flight.pop_front() else {
            return Ok(());
        };
        let Compressed {
            mut records,
            crc,
            zstd,
        } = self.zstd.back.recv().map_err(|_| worker_gone())??;
        let (start, end) = chunk.bounds.expect("a chunk in flight holds messages");
        // the record's head, then the compressed records as they are
        let mut head = vec![];
        head.u64(start);
        head.u64(end);
        head.u64(records.len() as u64);
        head.u32(crc);
        head.str("zstd");
        head.u64(zstd.len() as u64);
        let mut b = vec![op::CHUNK];
        b.u64((head.len() + zstd.len()) as u64);
        b.extend_from_slice(&head);
        let offset = self.pos;
        self.put(&b)?;
        self.put(&zstd)?;
        let length = self.pos - offset;
        let (message_indexes, bytes) = message_indexes(&chunk.index, self.pos);
        self.put(&bytes)?;
        self.chunks.push(ChunkIndex {
            start,
            end,
            offset,
            length,
            message_indexes,
            message_index_length: bytes.len() as u64,
            compressed: zstd.len() as u64,
            uncompressed: records.len() as u64,
        });
        records.clear();
        self.zstd.spare.push(records);
        Ok(())
    }

    /// Writes the last chunk, Data End, the summary, the Summary Offsets, Footer and magic;
    /// returns the sink (not synced).
    pub fn finish(mut self) -> io::Result<W> {
        self.settle()?;
        let mut b = vec![];
        b.u32(self.crc.clone().finalize());
        self.put_record(op::DATA_END, &b)?;
        let summary_start = self.pos;
        let (mut s, groups) = self.summary(summary_start);
        let offsets_start = summary_start + s.len() as u64;
        for (opcode, start, length) in groups {
            let mut body = vec![opcode];
            body.u64(start);
            body.u64(length);
            s.record(op::SUMMARY_OFFSET, &body);
        }
        s.push(op::FOOTER);
        s.u64(20);
        s.u64(summary_start);
        s.u64(offsets_start);
        let crc = crc32fast::hash(&s);
        s.u32(crc);
        s.extend_from_slice(MAGIC);
        self.put(&s)?;
        self.w.flush()?;
        Ok(self.w)
    }

    /// The summary section's groups from `at` on, and each group's (opcode, start, length).
    fn summary(&self, at: u64) -> (Vec<u8>, Vec<(u8, u64, u64)>) {
        let mut s = vec![];
        let mut groups = vec![];
        let mut group = |s: &mut Vec<u8>, opcode: u8, records: Vec<Vec<u8>>| {
            let start = at + s.len() as u64;
            for r in &records {
                s.record(opcode, r);
            }
            if !records.is_empty() {
                groups.push((opcode, start, at + s.len() as u64 - start));
            }
        };
        let schemas = self.schemas.iter().enumerate();
        group(
            &mut s,
            op::SCHEMA,
            schemas.map(|(i, x)| schema_body(i as u16 + 1, x)).collect(),
        );
        let channels = self.channels.iter().enumerate();
        group(
            &mut s,
            op::CHANNEL,
            channels
                .map(|(i, c)| channel_body(i as u16 + 1, c))
                .collect(),
        );
        group(&mut s, op::STATISTICS, vec![self.statistics()]);
        group(
            &mut s,
            op::CHUNK_INDEX,
            self.chunks.iter().map(chunk_index_body).collect(),
        );
        group(&mut s, op::ATTACHMENT_INDEX, self.attachments.clone());
        group(&mut s, op::METADATA_INDEX, self.metadata.clone());
        (s, groups)
    }

    fn statistics(&self) -> Vec<u8> {
        let (start, end) = self.bounds.unwrap_or((0, 0));
        let mut b = vec![];
        b.u64(self.counts.iter().sum());
        b.u16(self.schemas.len() as u16);
        b.u32(self.channels.len() as u32);
        b.u32(self.attachments.len() as u32);
        b.u32(self.metadata.len() as u32);
        b.u32(self.chunks.len() as u32);
        b.u64(start);
        b.u64(end);
        let counted: Vec<(usize, u64)> = self
            .counts
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, c)| c > 0)
            .collect();
        b.u32(10 * counted.len() as u32);
        for (slot, count) in counted {
            b.u16(slot as u16 + 1);
            b.u64(count);
        }
        b
    }
}

/// The Message Index records of a chunk's `index` (entries per channel id - 1), written at
/// file offset `at`: each channel's record offset, and the records' bytes.
fn message_indexes(index: &[Vec<(u64, u64)>], at: u64) -> (Vec<(u16, u64)>, Vec<u8>) {
    let (mut offsets, mut b) = (vec![], vec![]);
    for (slot, entries) in index.iter().enumerate() {
        if entries.is_empty() {
            continue;
        }
        let id = slot as u16 + 1;
        offsets.push((id, at + b.len() as u64));
        let mut body = Vec::with_capacity(6 + 16 * entries.len());
        body.u16(id);
        body.u32(16 * entries.len() as u32);
        for &(t, offset) in entries {
            body.u64(t);
            body.u64(offset);
        }
        b.record(op::MESSAGE_INDEX, &body);
    }
    (offsets, b)
}

/// A chunk's records compressed: the records (their buffer, for the next chunk), their CRC,
/// the zstd frame.
struct Compressed {
    records: Vec<u8>,
    crc: u32,
    zstd: Vec<u8>,
}

/// Chunks handed to the compressing thread and not yet written: two, so that the thread
/// filling chunks never waits for a compression that a moment's preemption delayed (on 2
/// cores the run, its recording and this thread share them), for one more chunk's memory.
const IN_FLIGHT: usize = 2;

/// The thread that compresses chunks, one at a time, in the order given.
struct Compressing {
    to: std::sync::mpsc::Sender<Vec<u8>>,
    back: std::sync::mpsc::Receiver<io::Result<Compressed>>,
    /// records buffers back from the thread, for the next chunks
    spare: Vec<Vec<u8>>,
}

impl Compressing {
    fn start(level: i32) -> io::Result<Compressing> {
        let mut zstd = zstd::bulk::Compressor::new(level)?;
        let (to, rx) = std::sync::mpsc::channel::<Vec<u8>>();
        let (tx, back) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("mcap-zstd".into())
            .spawn(move || {
                for records in rx {
                    let done = zstd.compress(&records).map(|zstd| Compressed {
                        crc: crc32fast::hash(&records),
                        records,
                        zstd,
                    });
                    if tx.send(done).is_err() {
                        return;
                    }
                }
            })?;
        Ok(Compressing {
            to,
            back,
            spare: vec![],
        })
    }
}

fn worker_gone() -> io::Error {
    io::Error::other("MCAP: the compressing thread stopped")
}

/// `bounds` (first, last time) widened to take `time`.
fn widen(bounds: &mut Option<(u64, u64)>, time: u64) {
    *bounds = Some(bounds.map_or((time, time), |(a, b)| (a.min(time), b.max(time))));
}

fn too_many(what: &str) -> io::Error {
    io::Error::other(format!("MCAP: more than 65,535 {what}"))
}

fn schema_body(id: u16, s: &Schema) -> Vec<u8> {
    let mut b = vec![];
    b.u16(id);
    b.str(&s.name);
    b.str(&s.encoding);
    b.u32(s.data.len() as u32);
    b.extend_from_slice(&s.data);
    b
}

fn channel_body(id: u16, c: &Channel) -> Vec<u8> {
    let mut b = vec![];
    b.u16(id);
    b.u16(c.schema);
    b.str(&c.topic);
    b.str(&c.encoding);
    string_map(&mut b, &BTreeMap::new());
    b
}

fn chunk_index_body(c: &ChunkIndex) -> Vec<u8> {
    let mut b = vec![];
    for x in [c.start, c.end, c.offset, c.length] {
        b.u64(x);
    }
    b.u32(10 * c.message_indexes.len() as u32);
    for &(id, at) in &c.message_indexes {
        b.u16(id);
        b.u64(at);
    }
    b.u64(c.message_index_length);
    b.str("zstd");
    b.u64(c.compressed);
    b.u64(c.uncompressed);
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use mcap::read::Options;

    /// Chunks of 4 KiB.
    const SMALL: ChunkSize = ChunkSize {
        per_channel: 1024,
        min: 4096,
        max: 4096,
    };

    /// Truth: the rule, per_channel x channels within min..=max.
    #[test]
    fn a_chunk_grows_with_the_channels_within_its_bounds() {
        let c = ChunkSize {
            per_channel: 4096,
            min: 1 << 20,
            max: 16 << 20,
        };
        assert_eq!(c.of(14), 1 << 20);
        assert_eq!(c.of(1000), 4096 * 1000);
        assert_eq!(c.of(3002), 4096 * 3002);
        assert_eq!(c.of(5000), 16 << 20);
        assert_eq!(c.of(usize::MAX), 16 << 20);
    }

    /// A message as sent: channel, time, data.
    type Sent = (u16, u64, Vec<u8>);

    /// A file of 3 channels (two sharing a schema, one without), metadata, an attachment and
    /// 3,000 messages over chunks of 4 KiB (dozens of chunks).
    fn file() -> (Vec<u8>, Vec<Sent>) {
        let mut w = McapWriter::new(Vec::new(), "p", "lib", SMALL, 1).unwrap();
        let a = w.add_schema("A", "jsonschema", b"{}").unwrap();
        assert_eq!(w.add_schema("A", "jsonschema", b"{}").unwrap(), a);
        let b = w.add_schema("B", "protobuf", b"\x01\x02").unwrap();
        let chans = [
            w.add_channel(a, "/a", "json").unwrap(),
            w.add_channel(b, "/b", "protobuf").unwrap(),
            w.add_channel(0, "/raw", "cbor").unwrap(),
        ];
        let meta: BTreeMap<String, String> = [("k".to_string(), "v".to_string())].into();
        w.metadata("m", &meta).unwrap();
        w.attach((5, 6), "x.toml", "application/toml", b"a = 1")
            .unwrap();
        let mut sent = vec![];
        for k in 0..1000u64 {
            for (i, &c) in chans.iter().enumerate() {
                let data = format!("{{\"k\":{k},\"i\":{i}}}").into_bytes();
                w.message(c, k as u32 + 1, 1_000 + 10 * k, &data).unwrap();
                sent.push((c, 1_000 + 10 * k, data));
            }
        }
        assert!(w.message(4, 1, 0, b"").is_err(), "no channel 4");
        (w.finish().unwrap(), sent)
    }

    /// Truth: the `mcap` crate's reader (an independent implementation of the
    /// specification): the messages stream back in order, on their channels and schemas,
    /// with every chunk's CRC checked; the attachment's CRC is checked as it is read.
    #[test]
    fn the_mcap_crate_reads_back_what_was_written() {
        let (bytes, sent) = file();
        let got: Vec<_> =
            mcap::MessageStream::new_with_options(&bytes, Options::ValidateChunkCrcs.into())
                .unwrap()
                .map(|m| m.unwrap())
                .collect();
        assert_eq!(got.len(), sent.len());
        for (m, (c, t, data)) in got.iter().zip(&sent) {
            assert_eq!((m.channel.id, m.log_time, m.publish_time), (*c, *t, *t));
            assert_eq!(&m.data[..], &data[..]);
        }
        let topic = |i: usize| &got[i].channel;
        assert_eq!(
            (topic(0).topic.as_str(), topic(0).message_encoding.as_str()),
            ("/a", "json")
        );
        assert_eq!(topic(0).schema.as_ref().unwrap().name, "A");
        assert_eq!(topic(1).schema.as_ref().unwrap().data.as_ref(), b"\x01\x02");
        assert!(topic(2).schema.is_none());
        assert_eq!(got[3].sequence, 2);
        let s = mcap::Summary::read(&bytes).unwrap().unwrap();
        let at = mcap::read::attachment(&bytes, &s.attachment_indexes[0]).unwrap();
        assert_eq!(
            (at.name.as_str(), &at.data[..], at.log_time),
            ("x.toml", &b"a = 1"[..], 5)
        );
        let m = mcap::read::metadata(&bytes, &s.metadata_indexes[0]).unwrap();
        assert_eq!(m.metadata["k"], "v");
    }

    /// Truth: the summary's figures counted from what was written, and the indexes the
    /// crate's indexed reader follows: each message index entry leads to its message.
    #[test]
    fn the_summary_and_indexes_lead_to_every_message() {
        let (bytes, sent) = file();
        let s = mcap::Summary::read(&bytes).unwrap().unwrap();
        let st = s.stats.as_ref().unwrap();
        assert_eq!(st.message_count, 3000);
        assert_eq!((st.schema_count, st.channel_count), (2, 3));
        assert_eq!((st.attachment_count, st.metadata_count), (1, 1));
        assert_eq!(st.chunk_count as usize, s.chunk_indexes.len());
        assert!(
            s.chunk_indexes.len() > 20,
            "{} chunks",
            s.chunk_indexes.len()
        );
        assert_eq!(
            (st.message_start_time, st.message_end_time),
            (1_000, 1_000 + 10 * 999)
        );
        assert!(st.channel_message_counts.values().all(|&c| c == 1000));
        let mut found = vec![];
        for ci in &s.chunk_indexes {
            let streamed: Vec<_> = s
                .stream_chunk(&bytes, ci)
                .unwrap()
                .map(|m| m.unwrap())
                .collect();
            assert_eq!(streamed.first().unwrap().log_time, ci.message_start_time);
            assert_eq!(streamed.last().unwrap().log_time, ci.message_end_time);
            for (channel, entries) in s.read_message_indexes(&bytes, ci).unwrap() {
                for e in entries {
                    let m = s.seek_message(&bytes, ci, &e).unwrap();
                    assert_eq!((m.channel.id, m.log_time), (channel.id, e.log_time));
                    found.push((m.channel.id, m.log_time, m.data.to_vec()));
                }
            }
        }
        found.sort();
        let mut want = sent.clone();
        want.sort();
        assert_eq!(found, want);
    }

    /// Truth: the specification's CRC ranges, computed here from the bytes: Data End's is
    /// of every byte before it, the Footer's of the summary through its own offset fields.
    #[test]
    fn the_data_and_summary_crcs_cover_their_ranges() {
        let (bytes, _) = file();
        let n = bytes.len();
        assert_eq!(&bytes[..8], MAGIC);
        assert_eq!(&bytes[n - 8..], MAGIC);
        let footer = &bytes[n - 8 - 29..n - 8];
        assert_eq!(footer[0], op::FOOTER);
        let u64_at = |b: &[u8], i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap());
        let summary_start = u64_at(footer, 9) as usize;
        let crc = u32::from_le_bytes(footer[25..29].try_into().unwrap());
        assert_eq!(crc, crc32fast::hash(&bytes[summary_start..n - 8 - 4]));
        let data_end = summary_start - 13;
        assert_eq!(bytes[data_end], op::DATA_END);
        let crc = u32::from_le_bytes(bytes[data_end + 9..summary_start].try_into().unwrap());
        assert_eq!(crc, crc32fast::hash(&bytes[..data_end]));
    }

    /// A disk that fills after `left` bytes.
    struct Full {
        left: usize,
    }

    impl Write for Full {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            if b.len() > self.left {
                return Err(io::Error::new(io::ErrorKind::StorageFull, "disk full"));
            }
            self.left -= b.len();
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    /// Truth: the sink's own error. A disk that fills mid-run makes a write or the finish
    /// fail with it (never a panic, never a hang on the compressing thread).
    #[test]
    fn a_full_disk_is_an_error_of_the_writer() {
        let mut w = McapWriter::new(Full { left: 20_000 }, "", "lib", SMALL, 1).unwrap();
        let c = w.add_channel(0, "/x", "json").unwrap();
        let mut failed = None;
        for k in 0..100_000u64 {
            let data = format!("{{\"k\":{k},\"pad\":\"{k:0>40}\"}}");
            if let Err(e) = w.message(c, k as u32 + 1, k, data.as_bytes()) {
                failed = Some(e);
                break;
            }
        }
        let e = match failed {
            Some(e) => e,
            None => w.finish().err().expect("the disk was full"),
        };
        assert_eq!(e.kind(), io::ErrorKind::StorageFull, "{e}");
    }
}
