//! Files a user keeps: written whole or not at all (a temporary name, fsync, rename), never
//! through a link planted at the temporary name; an output folder checked before anything
//! is written.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `dir/name` atomically (temporary file, fsync, rename).
pub fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<PathBuf> {
    let mut f = AtomicFile::create(dir, name)?;
    f.write_all(bytes)?;
    f.finish()
}

/// A file written as it goes under a temporary name and renamed into place by
/// [`AtomicFile::finish`]: a reader never sees half of it, and a run that fails or is
/// dropped first leaves the previous file as it was (the temporary one removed).
pub struct AtomicFile {
    out: Option<std::io::BufWriter<Writeback>>,
    tmp: PathBuf,
    path: PathBuf,
}

impl AtomicFile {
    /// Creates `dir/name`'s temporary file anew (never through a link planted there).
    pub fn create(dir: &Path, name: &str) -> std::io::Result<AtomicFile> {
        let path = dir.join(name);
        let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        Ok(AtomicFile {
            out: Some(std::io::BufWriter::with_capacity(
                1 << 20,
                Writeback::new(f),
            )),
            tmp,
            path,
        })
    }

    /// Appends `bytes`.
    pub fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.out
            .as_mut()
            .expect("open until finished")
            .write_all(bytes)
    }

    /// Flushes, syncs and renames the file into place.
    pub fn finish(mut self) -> std::io::Result<PathBuf> {
        let out = self.out.take().expect("open until finished");
        let f = out.into_inner().map_err(|e| e.into_error())?;
        f.file.sync_all()?;
        std::fs::rename(&self.tmp, &self.path)?;
        Ok(self.path.clone())
    }
}

/// As a writer (the MCAP file's): what [`AtomicFile::write_all`] does.
impl std::io::Write for AtomicFile {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.out.as_mut().expect("open until finished").write(bytes)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.as_mut().expect("open until finished").flush()
    }
}

/// Bytes written between two requests to start their write-out.
const WRITEBACK_EVERY: u64 = 8 << 20;

/// A file whose written bytes are handed to the disk as they go (every
/// [`WRITEBACK_EVERY`] bytes, `sync_file_range(SYNC_FILE_RANGE_WRITE)`, which starts the
/// write-out and does not wait for it): the disk writes while the run computes, and the
/// fsync that makes the file durable finds little left to write. That fsync, not this hint,
/// is what durability rests on; a filesystem that refuses the hint is written as before.
struct Writeback {
    file: std::fs::File,
    /// bytes written so far
    written: u64,
    /// bytes whose write-out has been requested
    started: u64,
}

impl Writeback {
    fn new(file: std::fs::File) -> Writeback {
        Writeback {
            file,
            written: 0,
            started: 0,
        }
    }
}

/// The range (offset, length) to hand to the disk once `written` bytes are in the file and
/// the first `started` are handed already: None until [`WRITEBACK_EVERY`] more are in.
fn writeback_due(written: u64, started: u64) -> Option<(u64, u64)> {
    (written - started >= WRITEBACK_EVERY).then_some((started, written - started))
}

impl std::io::Write for Writeback {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(bytes)?;
        self.written += n as u64;
        if let Some((at, len)) = writeback_due(self.written, self.started) {
            use std::os::fd::AsRawFd as _;
            // SAFETY: sync_file_range(2) on this open file's descriptor, a range within it.
            unsafe {
                libc::sync_file_range(
                    self.file.as_raw_fd(),
                    at as libc::off64_t,
                    len as libc::off64_t,
                    libc::SYNC_FILE_RANGE_WRITE,
                )
            };
            self.started = self.written;
        }
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Checks, before anything is written, that `dir` is (or can be made) a writable
/// directory: an existing directory, or a path whose nearest existing ancestor is one.
pub fn check_out_dir(dir: &Path) -> Result<(), String> {
    check_out_path("--out", dir)
}

/// `--mcap FILE`: a file that is not a directory, in a folder that is (or can be made)
/// writable; None: the default, `<out>/run.mcap`.
pub fn check_out_file(flag: &str, file: Option<&Path>) -> Result<(), String> {
    let Some(file) = file else { return Ok(()) };
    if file.is_dir() || file.file_name().is_none() {
        return Err(format!(
            "{flag} {}: is a directory, not a file",
            file.display()
        ));
    }
    let parent = file.parent().filter(|p| !p.as_os_str().is_empty());
    check_out_path(flag, parent.unwrap_or(Path::new(".")))
}

/// The directory `dir` is, or the nearest existing ancestor it would be made in (`.` for a
/// relative path with none); Err(the path that exists and is not a directory).
pub fn nearest_dir(dir: &Path) -> Result<PathBuf, PathBuf> {
    let mut at = dir.to_path_buf();
    loop {
        match std::fs::metadata(&at) {
            Ok(m) if m.is_dir() => return Ok(at),
            Ok(_) => return Err(at),
            Err(_) if at.pop() && !at.as_os_str().is_empty() => {}
            Err(_) => return Ok(PathBuf::from(".")),
        }
    }
}

/// The bytes free to an unprivileged writer on the filesystem of `dir` (None: unknown).
pub fn free_bytes(dir: &Path) -> Option<u64> {
    let at = nearest_dir(dir).ok()?;
    let c = std::ffi::CString::new(at.as_os_str().as_encoded_bytes()).ok()?;
    // SAFETY: statvfs(3) on a NUL-terminated path into a zeroed struct.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    (st.f_bavail as u64).checked_mul(st.f_frsize as u64)
}

/// [`check_out_dir`] for the option `flag`.
fn check_out_path(flag: &str, dir: &Path) -> Result<(), String> {
    let dir_shown = dir.display();
    let at = nearest_dir(dir)
        .map_err(|at| format!("{flag} {dir_shown}: {} is not a directory", at.display()))?;
    let c = std::ffi::CString::new(at.as_os_str().as_encoded_bytes())
        .map_err(|_| format!("{flag} {dir_shown}: not a valid path"))?;
    // SAFETY: access(2) on a NUL-terminated path.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } != 0 {
        return Err(format!(
            "{flag} {dir_shown}: {} is not writable: {}",
            at.display(),
            std::io::Error::last_os_error()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the disk is handed the bytes in whole ranges of WRITEBACK_EVERY: after 3.5 x
    /// WRITEBACK_EVERY bytes written in 1 MiB writes (as the buffer hands them), the first 3
    /// ranges are handed and the last half waits for the fsync.
    #[test]
    fn written_bytes_are_handed_to_the_disk_in_whole_ranges() {
        use std::io::Write as _;
        let dir = tempfile::tempdir().unwrap();
        let mut w = Writeback::new(std::fs::File::create(dir.path().join("f")).unwrap());
        let e = WRITEBACK_EVERY;
        let mib = vec![7u8; 1 << 20];
        while w.written < 7 * e / 2 {
            w.write_all(&mib).unwrap();
            assert_eq!(w.started % e, 0, "a whole range at a time");
        }
        assert_eq!((w.written, w.started), (7 * e / 2, 3 * e));
        assert_eq!(writeback_due(e - 1, 0), None);
        assert_eq!(writeback_due(e, 0), Some((0, e)));
    }

    /// Truth: a file of several write-back ranges (and a ragged end) reads back as written.
    #[test]
    fn a_file_handed_out_in_ranges_reads_back_whole() {
        let dir = tempfile::tempdir().unwrap();
        let bytes: Vec<u8> = (0..(5 * WRITEBACK_EVERY / 2 + 12_345))
            .map(|i| (i * 7 % 251) as u8)
            .collect();
        let at = write_atomic(dir.path(), "big.bin", &bytes).unwrap();
        assert_eq!(std::fs::read(at).unwrap(), bytes);
    }

    /// Truth: the file's name holds the old bytes until `finish`, the new ones after; one
    /// dropped unfinished leaves the old file and no temporary one; a link planted at the
    /// temporary name is replaced, its target untouched.
    #[test]
    fn a_streamed_file_is_old_until_finished_and_never_written_through_a_link() {
        let dir = tempfile::tempdir().unwrap();
        let (d, at) = (dir.path(), dir.path().join("f.csv"));
        std::fs::write(&at, b"old").unwrap();
        let mut f = AtomicFile::create(d, "f.csv").unwrap();
        f.write_all(b"new").unwrap();
        assert_eq!(std::fs::read(&at).unwrap(), b"old");
        f.finish().unwrap();
        assert_eq!(std::fs::read(&at).unwrap(), b"new");

        let mut g = AtomicFile::create(d, "f.csv").unwrap();
        g.write_all(b"half").unwrap();
        drop(g);
        assert_eq!(std::fs::read(&at).unwrap(), b"new");
        assert_eq!(
            std::fs::read_dir(d).unwrap().count(),
            1,
            "no temporary file left"
        );

        let target = d.join("target");
        std::fs::write(&target, b"precious").unwrap();
        let tmp = d.join(format!(".f.csv.tmp-{}", std::process::id()));
        std::os::unix::fs::symlink(&target, &tmp).unwrap();
        let mut h = AtomicFile::create(d, "f.csv").unwrap();
        h.write_all(b"newer").unwrap();
        h.finish().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"precious");
        assert_eq!(std::fs::read(&at).unwrap(), b"newer");
    }
}
