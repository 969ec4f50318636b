//! Where the view's messages go: the MCAP file (the `mcap-writer` crate's writer), and the live view's
//! WebSocket server (the foxglove SDK's). A message is encoded once, into
//! one reused buffer, and the same bytes go to both: the SDK's context, with its channel and
//! sink bookkeeping for every message, serves only the live view.

use crate::files::AtomicFile;
use foxglove::{Context, Encode, PartialMetadata, RawChannel, WebSocketServerHandle};
use mcap_writer::{ChunkSize, McapWriter};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::Error;

/// The MCAP file's chunks (uncompressed bytes): 4 KiB a channel, so that the writer's chunk
/// indexes (an offset for every channel in a chunk, kept until the file closes) take about
/// 1/256 of the recording whatever the robots (1,000 robots, 3,002 channels: 12 MiB chunks,
/// 5 MB of index for 1.3 GB); at least 1 MiB, so that a small run is compressed while it
/// goes on, at most 16 MiB.
const MCAP_CHUNK: ChunkSize = ChunkSize {
    per_channel: 4 << 10,
    min: 1 << 20,
    max: 16 << 20,
};

/// zstd's level for the chunks: its fastest positive level, a quarter of the bytes.
const ZSTD_LEVEL: i32 = 1;

/// One topic: its channel in the file, in the live view, and the file's sequence number of
/// its last message (counted from 1, per channel, as the MCAP specification suggests).
pub struct Topic {
    file: u16,
    live: Option<Arc<RawChannel>>,
    seq: u32,
}

/// The MCAP file, written under a temporary name and renamed to its own once closed (a run
/// that fails first leaves no half file, as with samples.csv).
struct File {
    w: McapWriter<AtomicFile>,
    path: PathBuf,
}

/// The file (if any) and the live view (if any).
pub struct Out {
    file: Option<File>,
    live: Option<(Arc<Context>, WebSocketServerHandle)>,
    buf: Vec<u8>,
    /// the first message the file could not take
    failed: Option<String>,
}

impl Out {
    /// `file`: the MCAP file's path, its metadata (name, key-value pairs) and attachments
    /// (name, media type, bytes) stamped `epoch`; `live`: the live view's context and server.
    pub fn open(
        file: Option<&Path>,
        metadata: (&str, BTreeMap<String, String>),
        attachments: &[(&str, &str, &[u8])],
        epoch: u64,
        live: Option<(Arc<Context>, WebSocketServerHandle)>,
    ) -> Result<Out, Error> {
        let file = match file {
            Some(path) => Some(File::create(path, metadata, attachments, epoch)?),
            None => None,
        };
        Ok(Out {
            file,
            live,
            buf: Vec::with_capacity(1 << 16),
            failed: None,
        })
    }

    /// The live view's port (None without one).
    pub fn port(&self) -> Option<u16> {
        self.live.as_ref().map(|(_, s)| s.port())
    }

    /// A topic of messages of type `T`, on both outputs.
    pub fn topic<T: Encode>(&mut self, name: &str) -> Result<Topic, Error> {
        let (schema, encoding) = (T::get_schema(), T::get_message_encoding());
        let file = match &mut self.file {
            Some(f) => {
                let id = match &schema {
                    Some(s) => f.w.add_schema(&s.name, &s.encoding, &s.data)?,
                    None => 0,
                };
                f.w.add_channel(id, name, &encoding)?
            }
            None => 0,
        };
        let live = match &self.live {
            Some((ctx, _)) => Some(
                foxglove::ChannelBuilder::new(name)
                    .message_encoding(encoding)
                    .schema(schema)
                    .context(ctx)
                    .build_raw()?,
            ),
            None => None,
        };
        Ok(Topic { file, live, seq: 0 })
    }

    /// `msg` on `topic`, logged at `at` (ns since the Unix epoch). A message the file cannot
    /// take is an error of the run's recording, reported when the file is closed.
    pub fn log<T: Encode>(&mut self, topic: &mut Topic, msg: &T, at: u64) {
        let live = topic.live.as_ref().filter(|c| c.has_sinks());
        // after the file's first error nothing more is written to it (the run goes on)
        let to_file = self.file.is_some() && self.failed.is_none();
        if !to_file && live.is_none() {
            return;
        }
        self.buf.clear();
        if msg.encode(&mut self.buf).is_err() {
            return;
        }
        topic.seq += 1;
        if let Some(f) = self.file.as_mut().filter(|_| to_file) {
            if let Err(e) = f.w.message(topic.file, topic.seq, at, &self.buf) {
                self.failed = Some(e.to_string());
            }
        }
        if let Some(c) = live {
            c.log_with_meta(&self.buf, PartialMetadata::with_log_time(at));
        }
    }

    /// Closes the file (synced, then renamed to its name) and stops the live view.
    pub fn close(self) -> Result<(), Error> {
        if let Some((_, s)) = self.live {
            s.stop().wait_blocking();
        }
        if let Some(File { w, path }) = self.file {
            if let Some(e) = self.failed {
                return Err(format!("{}: {e}", path.display()).into());
            }
            w.finish()?.finish()?;
        }
        Ok(())
    }
}

impl File {
    fn create(
        path: &Path,
        (name, metadata): (&str, BTreeMap<String, String>),
        attachments: &[(&str, &str, &[u8])],
        epoch: u64,
    ) -> Result<File, Error> {
        let file_name = path.file_name().ok_or("not a file name")?.to_string_lossy();
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        let out = AtomicFile::create(dir.unwrap_or(Path::new(".")), &file_name)?;
        let library = concat!("formation-supervisor/", env!("CARGO_PKG_VERSION"));
        let mut w = McapWriter::new(out, "", library, MCAP_CHUNK, ZSTD_LEVEL)?;
        w.metadata(name, &metadata)?;
        for &(name, media_type, data) in attachments {
            w.attach((epoch, epoch), name, media_type, data)?;
        }
        Ok(File {
            w,
            path: path.to_path_buf(),
        })
    }
}
