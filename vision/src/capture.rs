//! Frames in and out through OpenCV's `videoio`: a V4L2 camera, a video file or an image
//! sequence (a printf pattern, `frames/%05d.png`) as sources; a lossless video file (FFV1 in
//! .mkv or .avi) or an image sequence as the recording of what the camera saw.

use crate::error::Result;
use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use std::path::{Path, PathBuf};

/// A source of 8-bit grey frames.
pub struct Capture {
    cap: videoio::VideoCapture,
    name: String,
    live: bool,
    /// an image sequence: OpenCV reports 1 fps for these, which means nothing
    sequence: bool,
    frames: u64,
    buf: Mat,
}

/// One frame: the image, its number in the source (from 0) and, from a camera, its capture
/// time in seconds (the driver's timestamp; a file's frames have only their number).
pub struct Frame {
    pub image: Mat,
    pub index: u64,
    pub t: Option<f64>,
}

fn is_pattern(s: &str) -> bool {
    s.contains('%')
}

impl Capture {
    /// A V4L2 camera (`/dev/video0`), asked for `width` x `height` at `fps`. A missing device,
    /// one that is not a camera, or a camera that will not give the size asked for is an error
    /// naming the device.
    pub fn camera(device: &str, width: i32, height: i32, fps: f64) -> Result<Capture> {
        let p = Path::new(device);
        if !p.exists() {
            return Err(format!("--camera {device}: no such device").into());
        }
        let cap = videoio::VideoCapture::from_file(device, videoio::CAP_V4L2)?;
        if !cap.is_opened()? {
            return Err(format!(
                "--camera {device}: cannot open it as a V4L2 camera (busy, no permission, or not a camera)"
            )
            .into());
        }
        let mut c = Capture {
            cap,
            name: device.to_string(),
            live: true,
            sequence: false,
            frames: 0,
            buf: Mat::default(),
        };
        c.cap.set(videoio::CAP_PROP_FRAME_WIDTH, width as f64)?;
        c.cap.set(videoio::CAP_PROP_FRAME_HEIGHT, height as f64)?;
        c.cap.set(videoio::CAP_PROP_FPS, fps)?;
        let (w, h) = (
            c.cap.get(videoio::CAP_PROP_FRAME_WIDTH)? as i32,
            c.cap.get(videoio::CAP_PROP_FRAME_HEIGHT)? as i32,
        );
        if (w, h) != (width, height) {
            return Err(format!(
                "--camera {device}: gives {w}x{h}, the calibration is for {width}x{height}"
            )
            .into());
        }
        Ok(c)
    }

    /// A video file, or an image sequence named by a printf pattern. A missing file or one
    /// OpenCV cannot decode is an error naming it.
    pub fn file(path: &str) -> Result<Capture> {
        let api = if is_pattern(path) {
            let first = (0..2).any(|k| {
                frame_path(path, k)
                    .map(|p| Path::new(&p).exists())
                    .unwrap_or(false)
            });
            if !first {
                return Err(format!("{path}: no frame 0 or 1 of the sequence exists").into());
            }
            videoio::CAP_IMAGES
        } else {
            if !Path::new(path).exists() {
                return Err(format!("{path}: no such file").into());
            }
            videoio::CAP_FFMPEG
        };
        let cap = videoio::VideoCapture::from_file(path, api)?;
        if !cap.is_opened()? {
            return Err(format!("{path}: cannot open it as a video or image sequence").into());
        }
        Ok(Capture {
            cap,
            name: path.to_string(),
            live: false,
            sequence: is_pattern(path),
            frames: 0,
            buf: Mat::default(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether frames come at the camera's pace (true) or as fast as they are read (files).
    pub fn is_live(&self) -> bool {
        self.live
    }

    /// The source's frame rate, if it states one (an image sequence does not).
    pub fn fps(&self) -> Option<f64> {
        if self.sequence {
            return None;
        }
        let f = self.cap.get(videoio::CAP_PROP_FPS).ok()?;
        (f.is_finite() && f > 0.0).then_some(f)
    }

    /// The next frame as 8-bit grey; `None` at the end of a file. A camera that stops giving
    /// frames is an error.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        if !self.cap.read(&mut self.buf)? || self.buf.empty() {
            if self.live {
                return Err(format!("{}: the camera stopped giving frames", self.name).into());
            }
            return Ok(None);
        }
        let index = self.frames;
        self.frames += 1;
        let image = match self.buf.channels() {
            1 => self.buf.try_clone()?,
            3 => {
                let mut g = Mat::default();
                imgproc::cvt_color_def(&self.buf, &mut g, imgproc::COLOR_BGR2GRAY)?;
                g
            }
            c => return Err(format!("{}: frames with {c} channels", self.name).into()),
        };
        let t = match self.live {
            true => Some(self.cap.get(videoio::CAP_PROP_POS_MSEC)? * 1e-3),
            false => None,
        };
        Ok(Some(Frame { image, index, t }))
    }
}

/// Where the frames of a run go: a lossless video (FFV1; `.mkv` or `.avi`) or an image
/// sequence (a printf pattern; each frame its own PNG file, so a crash loses at most the frame
/// being written).
pub enum Recorder {
    Video(videoio::VideoWriter, String),
    Frames(String, u64),
}

impl Recorder {
    pub fn create(path: &str, width: i32, height: i32, fps: f64) -> Result<Recorder> {
        if let Some(dir) = Path::new(path).parent() {
            if !dir.as_os_str().is_empty() && !dir.is_dir() {
                return Err(format!("--record {path}: no directory {}", dir.display()).into());
            }
        }
        if is_pattern(path) {
            frame_path(path, 0)?;
            return Ok(Recorder::Frames(path.to_string(), 0));
        }
        let ext = Path::new(path).extension().and_then(|e| e.to_str());
        if !matches!(ext, Some("mkv" | "avi")) {
            return Err(format!(
                "--record {path}: a lossless video needs .mkv or .avi (or give a frames/%05d.png pattern)"
            )
            .into());
        }
        let fourcc = videoio::VideoWriter::fourcc('F', 'F', 'V', '1')?;
        let w = videoio::VideoWriter::new_with_backend(
            path,
            videoio::CAP_FFMPEG,
            fourcc,
            fps,
            Size::new(width, height),
            false,
        )?;
        if !w.is_opened()? {
            return Err(format!("--record {path}: cannot write an FFV1 video there").into());
        }
        Ok(Recorder::Video(w, path.to_string()))
    }

    pub fn write(&mut self, img: &Mat) -> Result<()> {
        match self {
            Recorder::Video(w, _) => w.write(img)?,
            Recorder::Frames(pattern, k) => {
                let p = frame_path(pattern, *k as usize)?;
                let tmp = format!("{p}.tmp.png");
                if !opencv::imgcodecs::imwrite(&tmp, img, &opencv::core::Vector::new())? {
                    return Err(format!("{tmp}: cannot write the frame").into());
                }
                std::fs::rename(&tmp, &p).map_err(|e| format!("{p}: {e}"))?;
                *k += 1;
            }
        }
        Ok(())
    }

    /// Closes a video (writes its index); frames are complete as they are written.
    pub fn finish(self) -> Result<()> {
        if let Recorder::Video(mut w, _) = self {
            w.release()?;
        }
        Ok(())
    }
}

/// Frames the recording thread may hold before the camera waits for it (about 3 s at 30 Hz,
/// 80 MB of 720p grey).
pub const RECORD_QUEUE: usize = 90;

/// A [`Recorder`] on a thread of its own: the camera hands it each frame and goes on (encoding
/// a noisy 720p frame losslessly takes longer than a 30 Hz period here). Every frame is
/// written, in order: when the queue is full the camera waits, and that is counted.
pub struct BackgroundRecorder {
    tx: Option<std::sync::mpsc::SyncSender<Mat>>,
    thread: Option<std::thread::JoinHandle<std::result::Result<(), String>>>,
    /// frames the camera had to wait for the recorder, and how long in all
    pub waited: u64,
    pub waited_s: f64,
}

impl BackgroundRecorder {
    pub fn start(rec: Recorder) -> BackgroundRecorder {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Mat>(RECORD_QUEUE);
        let thread = std::thread::spawn(move || -> std::result::Result<(), String> {
            let mut rec = rec;
            for img in rx {
                rec.write(&img).map_err(|e| e.to_string())?;
            }
            rec.finish().map_err(|e| e.to_string())
        });
        BackgroundRecorder {
            tx: Some(tx),
            thread: Some(thread),
            waited: 0,
            waited_s: 0.0,
        }
    }

    /// Queues a copy of the frame (waiting if the queue is full); an error if the recording
    /// thread stopped (its error comes with `finish`).
    pub fn write(&mut self, img: &Mat) -> Result<()> {
        let copy = img.try_clone()?;
        let tx = self.tx.as_ref().expect("not finished");
        match tx.try_send(copy) {
            Ok(()) => Ok(()),
            Err(std::sync::mpsc::TrySendError::Full(copy)) => {
                let t0 = std::time::Instant::now();
                tx.send(copy).map_err(|_| "the recording stopped")?;
                self.waited += 1;
                self.waited_s += t0.elapsed().as_secs_f64();
                Ok(())
            }
            Err(std::sync::mpsc::TrySendError::Disconnected(_)) => {
                Err("the recording stopped".into())
            }
        }
    }

    /// Writes what is queued and closes the recording.
    pub fn finish(mut self) -> Result<()> {
        drop(self.tx.take());
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r.map_err(Into::into),
            Some(Err(_)) => Err("the recording thread panicked".into()),
            None => Ok(()),
        }
    }
}

/// Where a recording's calibration goes, beside it: `run.mkv` -> `run.toml`; an image sequence
/// `frames/%05d.png` -> `frames/calibration.toml`.
pub fn calibration_beside(record: &str) -> PathBuf {
    let p = Path::new(record);
    if is_pattern(record) {
        p.parent()
            .unwrap_or(Path::new("."))
            .join("calibration.toml")
    } else {
        p.with_extension("toml")
    }
}

/// The path of frame k of an image sequence named by a printf pattern (`frames/%05d.png`).
pub fn frame_path(pattern: &str, k: usize) -> Result<String> {
    let start = pattern
        .find('%')
        .ok_or_else(|| format!("--input {pattern}: needs a %d or %05d for the frame number"))?;
    let rest = &pattern[start + 1..];
    let end = rest
        .find('d')
        .ok_or_else(|| format!("--input {pattern}: needs a %d or %05d for the frame number"))?;
    let spec = &rest[..end];
    let width: usize = if spec.is_empty() {
        0
    } else {
        spec.trim_start_matches('0')
            .parse()
            .map_err(|_| format!("--input {pattern}: bad width `{spec}`"))?
    };
    Ok(format!(
        "{}{:0width$}{}",
        &pattern[..start],
        k,
        &rest[end + 1..],
        width = width
    ))
}
