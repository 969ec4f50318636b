//! A pseudo-terminal standing in for a robot's serial device: the emulator holds the
//! master, the link opens the slave through a stable path (a symlink, like a udev rule's
//! `/dev/robot1`), replaced atomically when the emulator restarts.

use std::fs::File;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd};
use std::path::{Path, PathBuf};

pub struct Pty {
    pub master: File,
    /// held open so that the master never sees a hang-up while no link is connected
    _slave: File,
    pub link: PathBuf,
    /// the slave's own name (`/dev/pts/N`)
    pub name: String,
}

fn check(r: libc::c_int, what: &str) -> io::Result<libc::c_int> {
    if r < 0 {
        let e = io::Error::last_os_error();
        return Err(io::Error::new(e.kind(), format!("{what}: {e}")));
    }
    Ok(r)
}

impl Pty {
    /// Opens a pseudo-terminal in raw mode (no echo, no line editing: a byte line) and
    /// points `link` at its slave. A `link` that exists and is not a symlink is refused
    /// (never clobbers a file).
    pub fn open(link: &Path) -> io::Result<Pty> {
        if let Ok(m) = std::fs::symlink_metadata(link) {
            if !m.file_type().is_symlink() {
                return Err(io::Error::new(
                    io::ErrorKind::AlreadyExists,
                    format!("{}: exists and is not a symlink", link.display()),
                ));
            }
        }
        // SAFETY: plain libc calls on a descriptor we own; ptsname_r writes into `name`.
        let (master, slave, name) = unsafe {
            let m = check(
                libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC),
                "posix_openpt",
            )?;
            let master = File::from_raw_fd(m);
            check(libc::grantpt(m), "grantpt")?;
            check(libc::unlockpt(m), "unlockpt")?;
            let mut buf = [0 as libc::c_char; 128];
            check(libc::ptsname_r(m, buf.as_mut_ptr(), buf.len()), "ptsname_r")?;
            let name = std::ffi::CStr::from_ptr(buf.as_ptr())
                .to_string_lossy()
                .into_owned();
            let s = check(
                libc::open(
                    buf.as_ptr(),
                    libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
                ),
                "open slave",
            )?;
            let slave = File::from_raw_fd(s);
            let mut t: libc::termios = std::mem::zeroed();
            check(libc::tcgetattr(s, &mut t), "tcgetattr")?;
            libc::cfmakeraw(&mut t);
            check(libc::tcsetattr(s, libc::TCSANOW, &t), "tcsetattr")?;
            (master, slave, name)
        };
        let tmp = link.with_extension(format!("tmp{}", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&name, &tmp)?;
        // (rename replaces a symlink atomically: a link process opening the path sees the
        // old device or the new one, never none)
        std::fs::rename(&tmp, link)?;
        Ok(Pty {
            master,
            _slave: slave,
            link: link.to_path_buf(),
            name,
        })
    }

    /// Waits up to `timeout_ms` for any of `ptys` to have bytes; which do.
    pub fn ready(ptys: &[&Pty], timeout_ms: i32) -> Vec<bool> {
        let mut fds: Vec<libc::pollfd> = ptys
            .iter()
            .map(|p| libc::pollfd {
                fd: p.master.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        // SAFETY: fds is a valid array of pollfd of the given length.
        let r = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, timeout_ms) };
        fds.iter()
            .map(|f| r > 0 && f.revents & libc::POLLIN != 0)
            .collect()
    }
}

impl Drop for Pty {
    /// The device goes away with the emulator: its path no longer names it (unless a
    /// newer emulator has taken the path over).
    fn drop(&mut self) {
        if std::fs::read_link(&self.link).is_ok_and(|t| t == Path::new(&self.name)) {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}
