//! Wake-ups between the processes of a domain: one futex word per process in a small shared
//! memory file, `/dev/shm/fm_<domain>_doorbells`. The messages themselves travel on iceoryx2;
//! a doorbell only says "look again".
//!
//! Why not iceoryx2's event service: its Linux implementation is a unix datagram socket, so a
//! notify is a `sendto` even when nobody waits, and a wait about six syscalls (measured: half
//! of an agent's CPU per sample went there). Here ringing a bell nobody waits at is one
//! atomic add, and a wait is one `futex` call.
//!
//! Protocol (a seqlock-like counter): the ringer publishes its message, then increments the
//! slot's counter and wakes the waiters if the slot says someone waits. A waiter remembers
//! the counter it last saw; `wait` returns at once if the counter moved since, else it
//! announces itself and sleeps in `FUTEX_WAIT` on that value (which returns at once if the
//! counter moved in between). Any message published before a ring is therefore seen by the
//! check that follows the `wait` it ends.

use crate::{Domain, MAX_AGENTS};
use std::sync::atomic::{AtomicU32, Ordering::SeqCst};
use std::sync::Arc;
use std::time::Duration;

/// Who a doorbell belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Who {
    /// robot k's agent, k from 1
    Agent(usize),
    Plant,
    Vision,
    Supervisor,
}

impl Who {
    fn slot(self) -> usize {
        match self {
            Who::Agent(k) => {
                assert!((1..=MAX_AGENTS).contains(&k), "agent {k} out of range");
                k - 1
            }
            Who::Plant => MAX_AGENTS,
            Who::Vision => MAX_AGENTS + 1,
            Who::Supervisor => MAX_AGENTS + 2,
        }
    }
}

#[repr(C)]
struct Slot {
    rung: AtomicU32,
    waiting: AtomicU32,
}

const SLOTS: usize = MAX_AGENTS + 8;
const BYTES: usize = 4096;
const _: () = assert!(SLOTS * std::mem::size_of::<Slot>() <= BYTES);

struct Map {
    base: *mut Slot,
}

// SAFETY: the mapping is shared memory accessed only through atomics.
unsafe impl Send for Map {}
// SAFETY: as above.
unsafe impl Sync for Map {}

impl Drop for Map {
    fn drop(&mut self) {
        // SAFETY: base is the start of a BYTES mapping made in `open`, unmapped once.
        unsafe { libc::munmap(self.base.cast(), BYTES) };
    }
}

/// The doorbells of a domain (cheap to clone).
#[derive(Clone)]
pub struct Doorbells {
    map: Arc<Map>,
}

/// The file of a domain's doorbells.
pub fn doorbell_path(domain: &Domain) -> std::path::PathBuf {
    std::path::Path::new("/dev/shm").join(format!("{}doorbells", domain.prefix()))
}

impl Doorbells {
    /// Opens (or creates) the domain's doorbells.
    pub fn open(domain: &Domain) -> Result<Doorbells, String> {
        use std::os::unix::io::AsRawFd;
        let path = doorbell_path(domain);
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let len = f
            .metadata()
            .map_err(|e| format!("{}: {e}", path.display()))?
            .len();
        if len < BYTES as u64 {
            // Zero-filled: every counter starts at 0, nobody waiting.
            f.set_len(BYTES as u64)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        // SAFETY: mapping BYTES of a file that is at least BYTES long, shared, read-write.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                BYTES,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                f.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(format!(
                "{}: cannot map it: {}",
                path.display(),
                std::io::Error::last_os_error()
            ));
        }
        Ok(Doorbells {
            map: Arc::new(Map { base: p.cast() }),
        })
    }

    fn slot(&self, who: Who) -> &Slot {
        // SAFETY: slot() < SLOTS and SLOTS slots fit in the mapping, which lives as long as
        // self; Slot is two atomics, valid for any bit pattern.
        unsafe { &*self.map.base.add(who.slot()) }
    }

    /// Rings `who`'s bell: one atomic add, and a `futex` wake only if it waits.
    pub fn ring(&self, who: Who) {
        let s = self.slot(who);
        s.rung.fetch_add(1, SeqCst);
        if s.waiting.load(SeqCst) != 0 {
            // SAFETY: FUTEX_WAKE on a valid, aligned u32 in shared memory.
            unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    s.rung.as_ptr(),
                    libc::FUTEX_WAKE,
                    i32::MAX,
                    std::ptr::null::<libc::timespec>(),
                );
            }
        }
    }

    /// `who`'s own bell, to wait at.
    pub fn bell(&self, who: Who) -> Bell {
        let last = self.slot(who).rung.load(SeqCst);
        Bell {
            bells: self.clone(),
            who,
            last,
        }
    }
}

/// One process's bell.
pub struct Bell {
    bells: Doorbells,
    who: Who,
    last: u32,
}

impl Bell {
    /// Waits until the bell rings (or rang since the last wait returned), at most `timeout`;
    /// true if it rang.
    pub fn wait(&mut self, timeout: Duration) -> bool {
        let s = self.bells.slot(self.who);
        let now = s.rung.load(SeqCst);
        if now != self.last {
            self.last = now;
            return true;
        }
        s.waiting.fetch_add(1, SeqCst);
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: FUTEX_WAIT on a valid, aligned u32 in shared memory, with a relative
        // timeout; it returns at once if the word is no longer `now`.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                s.rung.as_ptr(),
                libc::FUTEX_WAIT,
                now,
                &ts as *const libc::timespec,
            );
        }
        s.waiting.fetch_sub(1, SeqCst);
        let after = s.rung.load(SeqCst);
        let rang = after != self.last;
        self.last = after;
        rang
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn domain(tag: &str) -> Domain {
        Domain(format!("unit-{}-{tag}", std::process::id()))
    }

    /// Truth: the protocol. A ring before the wait is not lost; a wait nobody rings for
    /// times out (and says so); a ring from another thread ends a wait in progress.
    #[test]
    fn a_ring_is_never_lost_and_a_silent_bell_times_out() {
        let d = domain("bell");
        let bells = Doorbells::open(&d).unwrap();
        let mut bell = bells.bell(Who::Agent(3));
        bells.ring(Who::Agent(3));
        assert!(bell.wait(Duration::from_secs(5)), "rung before the wait");
        let t0 = Instant::now();
        assert!(!bell.wait(Duration::from_millis(30)), "nobody rang");
        assert!(t0.elapsed() >= Duration::from_millis(25));
        // Another bell's ring is not ours.
        bells.ring(Who::Plant);
        assert!(!bell.wait(Duration::from_millis(10)));
        let other = Doorbells::open(&d).unwrap(); // as another process would
        let h = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            other.ring(Who::Agent(3));
        });
        let t0 = Instant::now();
        assert!(bell.wait(Duration::from_secs(5)));
        assert!(
            t0.elapsed() < Duration::from_secs(4),
            "woken, not timed out"
        );
        h.join().unwrap();
        std::fs::remove_file(doorbell_path(&d)).unwrap();
    }
}
