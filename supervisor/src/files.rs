//! Files a user keeps: written whole or not at all (a temporary name, fsync, rename), never
//! through a link planted at the temporary name; an output folder checked before anything
//! is written.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `dir/name` atomically (temporary file, fsync, rename).
pub fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<PathBuf> {
    let final_path = dir.join(name);
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    {
        // Created anew (never through a link or a file planted at the temporary name).
        let _ = std::fs::remove_file(&tmp);
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, &final_path)?;
    Ok(final_path)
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

/// [`check_out_dir`] for the option `flag`.
fn check_out_path(flag: &str, dir: &Path) -> Result<(), String> {
    let dir_shown = dir.display();
    let mut at = dir.to_path_buf();
    loop {
        match std::fs::metadata(&at) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => {
                return Err(format!(
                    "{flag} {dir_shown}: {} is not a directory",
                    at.display()
                ))
            }
            Err(_) if at.pop() && !at.as_os_str().is_empty() => {}
            Err(_) => {
                at = PathBuf::from(".");
                break;
            }
        }
    }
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
