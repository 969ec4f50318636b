//! `supervisor replay FILE.mcap`: a recording served again to the live view, every channel
//! with its own schema, at the recording's pace times `--speed`, from the moment a viewer
//! subscribes (so that it sees the run from its first sample).

use crate::load::InputError;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, PartialMetadata, RawChannel, Schema};
use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::Error;

/// The largest recording replayed (it is read whole).
const MAX_MCAP_BYTES: u64 = 8 << 30;

/// Set once a viewer subscribes to a channel.
#[derive(Default)]
struct Watched(AtomicBool);

impl ServerListener for Watched {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// A recorded message: when, on which topic, what.
struct Recorded {
    log_time: u64,
    topic: String,
    data: Vec<u8>,
}

/// The replay's channels, by topic.
type Channels = HashMap<String, Arc<RawChannel>>;

/// Reads `path`'s messages (in log-time order) and declares its channels on `ctx`.
fn read(path: &Path, ctx: &Arc<Context>) -> Result<(Vec<Recorded>, Channels), InputError> {
    let bad = |why: String| InputError(format!("{}: {why}", path.display()));
    let meta = std::fs::metadata(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    if !meta.is_file() || meta.len() > MAX_MCAP_BYTES {
        return Err(bad(format!(
            "not a regular file of at most {MAX_MCAP_BYTES} bytes"
        )));
    }
    let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    let stream =
        mcap::MessageStream::new(&bytes).map_err(|e| bad(format!("not an MCAP file: {e}")))?;
    let mut channels = HashMap::new();
    let mut out = Vec::new();
    for m in stream {
        let m = m.map_err(|e| bad(format!("not an MCAP file: {e}")))?;
        let topic = m.channel.topic.clone();
        if !channels.contains_key(&topic) {
            let schema = m
                .channel
                .schema
                .as_ref()
                .map(|s| Schema::new(s.name.clone(), s.encoding.clone(), s.data.to_vec()));
            let ch = ctx
                .channel_builder(topic.clone())
                .message_encoding(m.channel.message_encoding.clone())
                .schema(schema)
                .build_raw()
                .map_err(|e| bad(format!("channel {topic}: {e}")))?;
            channels.insert(topic.clone(), ch);
        }
        out.push(Recorded {
            log_time: m.log_time,
            topic,
            data: m.data.to_vec(),
        });
    }
    out.sort_by_key(|r| r.log_time);
    Ok((out, channels))
}

pub fn replay(path: &Path, live: &str, speed: f64) -> Result<(), Error> {
    if !(speed.is_finite() && (1e-3..=1e4).contains(&speed)) {
        return Err(Box::new(InputError(format!(
            "--speed {speed}: 0.001 to 10000"
        ))));
    }
    let ctx = Context::new();
    let (messages, channels) = read(path, &ctx)?;
    let watched = Arc::new(Watched::default());
    let server = crate::view::serve_with(&ctx, live, Some(watched.clone()))
        .map_err(|e| InputError(e.to_string()))?;
    eprintln!(
        "live view: ws://{}:{} (waiting for a viewer)",
        live.rsplit_once(':').map_or("127.0.0.1", |(h, _)| h),
        server.port()
    );
    while !watched.0.load(Ordering::Relaxed) {
        if wire::termination_requested() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // a moment for the viewer's other subscriptions to arrive
    std::thread::sleep(Duration::from_millis(200));
    let (t0, start) = (messages.first().map_or(0, |m| m.log_time), Instant::now());
    for m in &messages {
        let due = Duration::from_secs_f64((m.log_time - t0) as f64 / 1e9 / speed);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        if wire::termination_requested() {
            break;
        }
        channels[&m.topic].log_with_meta(
            &m.data,
            PartialMetadata {
                log_time: Some(m.log_time),
            },
        );
    }
    eprintln!("replayed {} messages of {}", messages.len(), path.display());
    std::thread::sleep(Duration::from_millis(200)); // the last ones out of the server
    server.stop().wait_blocking();
    Ok(())
}
