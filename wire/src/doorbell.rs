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
    /// robot k's agent, k from 1: its neighbours' states
    Agent(usize),
    /// every agent: a sample's frames (or control) are out. The pose source rings it once per
    /// sample, after the last frame, and one `futex` wake reaches every waiting agent (a bell
    /// per agent cost the pose source a wake-up syscall per agent, 3-20 us each here).
    Agents,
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
            Who::Agents => MAX_AGENTS + 3,
        }
    }
}

/// One process's bell, alone on its cache line: a ring on one bell does not move another's
/// line between the cores.
#[repr(C, align(64))]
struct Slot {
    rung: AtomicU32,
    waiting: AtomicU32,
    /// 0, or the count at which the (single) waiter wants to be woken: rings before it are
    /// counted without a wake-up syscall. See [`Bell::wait_for`].
    want: AtomicU32,
}

const SLOTS: usize = MAX_AGENTS + 8;
const BYTES: usize = 8192;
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

    /// Rings `who`'s bell: one atomic add, and a `futex` wake only if it waits (and, if it
    /// waits for several rings, only at the last of them).
    pub fn ring(&self, who: Who) {
        let s = self.slot(who);
        let now = s.rung.fetch_add(1, SeqCst).wrapping_add(1);
        if s.waiting.load(SeqCst) == 0 {
            return;
        }
        let want = s.want.load(SeqCst);
        if want == 0 || now.wrapping_sub(want) as i32 >= 0 {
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

    /// Control for every agent (a stop, a topology switch): the shared bell and each agent's
    /// own, so that it reaches an agent between samples as well as one waiting for its
    /// neighbours.
    pub fn ring_all_agents(&self, n: usize) {
        self.ring(Who::Agents);
        for k in 1..=n.clamp(1, MAX_AGENTS) {
            self.ring(Who::Agent(k));
        }
    }

    /// A stop for the whole domain: every bell (the agents', the plant's, the camera's, the
    /// supervisor's).
    pub fn ring_everyone(&self, n: usize) {
        for who in [Who::Plant, Who::Vision, Who::Supervisor] {
            self.ring(who);
        }
        self.ring_all_agents(n);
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
        self.wait_for(1, timeout)
    }

    /// Waits until the bell has rung `rings` times since the last wait returned (or at
    /// least once, if someone else also waits at it), at most `timeout`; true if it rang.
    ///
    /// For a waiter that knows how many messages it still expects (the plant: one command
    /// per agent; an agent: one state per neighbour): each message is rung once after it is
    /// published, so the rings still to come for them are all counted after `last`, and the
    /// count reaches `last + rings` at the latest when the last of them is out. Other rings
    /// may end the wait earlier; the caller looks again and waits again, as after any wake.
    pub fn wait_for(&mut self, rings: u32, timeout: Duration) -> bool {
        let s = self.bells.slot(self.who);
        let now = s.rung.load(SeqCst);
        if now != self.last {
            self.last = now;
            return true;
        }
        let want = match self.who {
            // a bell of many waiters wakes them all at every ring
            Who::Agents => 0,
            _ => self.last.wrapping_add(rings.max(1)),
        };
        // (a sum that wraps to 0 means "any ring": an early wake, which is harmless)
        s.want.store(want, SeqCst);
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

    /// Truth: the counting protocol. A waiter that expects three rings is not woken by the
    /// first two (the ringers make no wake-up call: it is still asleep 150 ms later) and is
    /// woken at once by the third; every waiter at the agents' shared bell is woken by one
    /// ring.
    #[test]
    fn a_counted_wait_wakes_at_its_last_ring_and_the_shared_bell_wakes_everyone() {
        use std::sync::atomic::AtomicBool;
        let d = domain("count");
        let bells = Doorbells::open(&d).unwrap();
        let woke = Arc::new(AtomicBool::new(false));
        let (mut bell, w) = (bells.bell(Who::Plant), woke.clone());
        let h = std::thread::spawn(move || {
            let t0 = Instant::now();
            let rang = bell.wait_for(3, Duration::from_secs(10));
            w.store(true, SeqCst);
            (rang, t0.elapsed())
        });
        std::thread::sleep(Duration::from_millis(50));
        bells.ring(Who::Plant);
        bells.ring(Who::Plant);
        std::thread::sleep(Duration::from_millis(150));
        assert!(!woke.load(SeqCst), "two rings of three woke the waiter");
        bells.ring(Who::Plant);
        let (rang, took) = h.join().unwrap();
        assert!(rang);
        assert!(
            took < Duration::from_secs(5),
            "woken by the third ring, not the timeout"
        );

        let waiters: Vec<_> = (0..3)
            .map(|_| {
                let mut bell = bells.bell(Who::Agents);
                std::thread::spawn(move || bell.wait(Duration::from_secs(10)))
            })
            .collect();
        std::thread::sleep(Duration::from_millis(100));
        let t0 = Instant::now();
        bells.ring(Who::Agents);
        for w in waiters {
            assert!(w.join().unwrap());
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "one ring woke all three"
        );
        std::fs::remove_file(doorbell_path(&d)).unwrap();
    }
}
