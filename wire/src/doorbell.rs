//! Wake-ups between the processes of a domain: one futex word per process in a small shared
//! memory file, `/dev/shm/fm_<domain>_doorbells`. The messages themselves travel on iceoryx2;
//! a doorbell only says "look again".
//!
//! Why not iceoryx2's event service: its default implementation is a unix datagram socket, so
//! a notify is a `sendto` even when nobody waits, and a wait about six syscalls; its
//! semaphore-based one is a `sem_post` per notify and a semaphore per listener (no shared
//! bell for every agent). Here ringing a bell nobody waits at is one atomic add, and a wait
//! is one `futex` call. `supervisor bench` measures the three (`wire::wake`; docs/performance.md).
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
    /// per agent would cost the pose source a wake-up call per agent).
    Agents,
    /// the plant (`plant-sim`, or the robots' side of a live run): the agents' commands
    Plant,
    /// the camera (`vision`): the plant's ground truth of a sample
    Vision,
    /// the supervisor: records, statuses, and requests for the plan
    Supervisor,
    /// the host's gateway (`gateway`): once one has joined, every ring also rings it, so that
    /// it looks for what to carry to the other hosts
    Gateway,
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
            Who::Gateway => MAX_AGENTS + 4,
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
/// The header's bytes, before the first slot (one cache line).
const HEADER: usize = 64;
const _: () = assert!(HEADER + SLOTS * std::mem::size_of::<Slot>() <= BYTES);

/// "fmbells\0": what a doorbell file starts with.
const MAGIC: u64 = u64::from_le_bytes(*b"fmbells\0");
/// The layout of the slots after the header; a file of another layout is refused.
const LAYOUT: u32 = 3;
/// The slot after the bells' (nobody waits at it) whose counter counts the control messages
/// published for the agents: an agent looks at control only when it moved.
const CONTROL_NEWS: usize = MAX_AGENTS + 5;
const _: () = assert!(CONTROL_NEWS < SLOTS);

/// The file's first bytes: whose file it is and how it is laid out. Written once, by the
/// process that creates the file (before any other can know it exists), and checked by every
/// process that opens it.
#[repr(C)]
struct Header {
    magic: u64,
    layout: u32,
    slots: u32,
    /// the agents of the system that created it
    agents: u32,
    /// 0, or 1 once a gateway joined the host (read and written as an atomic)
    gateway: u32,
}

struct Map {
    base: *mut u8,
}

// SAFETY: the mapping is shared memory accessed only through atomics (the header is written
// before the file is published and only read after).
unsafe impl Send for Map {}
// SAFETY: as above.
unsafe impl Sync for Map {}

impl Drop for Map {
    fn drop(&mut self) {
        // SAFETY: base is the start of a BYTES mapping made in `map`, unmapped once.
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

fn map(f: &std::fs::File, path: &std::path::Path) -> Result<Map, String> {
    use std::os::unix::io::AsRawFd;
    // SAFETY: mapping BYTES of a file that is BYTES long (checked or set by the caller),
    // shared, read-write.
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
    Ok(Map { base: p.cast() })
}

impl Doorbells {
    /// Creates the domain's doorbells for a system of `agents` robots: a new file, never one
    /// that exists (a stale one is removed first; call this only while holding the domain's
    /// supervisor role, with no live process in the domain), never through a symlink,
    /// readable and writable by this user only.
    pub fn create(domain: &Domain, agents: usize) -> Result<Doorbells, String> {
        use std::os::unix::fs::OpenOptionsExt;
        let path = doorbell_path(domain);
        let fail = |e: std::io::Error| format!("{}: {e}", path.display());
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(fail(e)),
        }
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| {
                format!(
                    "{}: cannot create it anew ({e}): another process made it just now",
                    path.display()
                )
            })?;
        // Zero-filled: every counter starts at 0, nobody waiting.
        f.set_len(BYTES as u64).map_err(fail)?;
        let m = map(&f, &path)?;
        // SAFETY: the header fits in the first HEADER bytes of the mapping; nobody else has
        // the file yet.
        unsafe {
            m.base.cast::<Header>().write(Header {
                magic: MAGIC,
                layout: LAYOUT,
                slots: SLOTS as u32,
                agents: agents as u32,
                gateway: 0,
            })
        };
        Ok(Doorbells { map: Arc::new(m) })
    }

    /// Opens the domain's doorbells, which the supervisor created: a regular file of this
    /// user (not a symlink), of the right size and header. Returns them and the number of
    /// agents they were made for.
    pub fn open(domain: &Domain) -> Result<(Doorbells, usize), String> {
        use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
        let path = doorbell_path(domain);
        let bad = |why: String| format!("{}: {why}", path.display());
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| bad(format!("{e} (is the supervisor running in this domain?)")))?;
        let meta = f.metadata().map_err(|e| bad(e.to_string()))?;
        // SAFETY: geteuid cannot fail.
        let me = unsafe { libc::geteuid() };
        if !meta.is_file() || meta.uid() != me || meta.len() != BYTES as u64 {
            return Err(bad(format!(
                "not a doorbell file of this user (a regular file of {BYTES} bytes owned by \
                 uid {me}): refusing it"
            )));
        }
        let m = map(&f, &path)?;
        // SAFETY: the header lies in the mapping; it is plain data.
        let h = unsafe { m.base.cast::<Header>().read() };
        if h.magic != MAGIC || h.layout != LAYOUT || h.slots != SLOTS as u32 {
            return Err(bad(format!(
                "not a doorbell file of layout {LAYOUT} (header {:#x}, layout {}, {} slots): \
                 refusing it",
                h.magic, h.layout, h.slots
            )));
        }
        if h.agents as usize > MAX_AGENTS {
            return Err(bad(format!("made for {} agents: refusing it", h.agents)));
        }
        Ok((Doorbells { map: Arc::new(m) }, h.agents as usize))
    }

    fn slot(&self, who: Who) -> &Slot {
        // SAFETY: slot() < SLOTS and SLOTS slots fit in the mapping after the header, which
        // lives as long as self; Slot is three atomics, valid for any bit pattern.
        unsafe { &*self.map.base.add(HEADER).cast::<Slot>().add(who.slot()) }
    }

    fn gateway_flag(&self) -> &AtomicU32 {
        // SAFETY: the field lies in the header, inside the mapping, aligned for a u32; it is
        // only ever accessed as an atomic once the file is published.
        unsafe {
            &*self
                .map
                .base
                .add(std::mem::offset_of!(Header, gateway))
                .cast::<AtomicU32>()
        }
    }

    /// From now on every ring of this host's bells also rings the gateway's.
    pub fn join_gateway(&self) {
        self.gateway_flag().store(1, SeqCst);
    }

    /// Rings `who`'s bell: one atomic add, and a `futex` wake only if it waits (and, if it
    /// waits for several rings, only at the last of them). With a gateway on the host, its
    /// bell too: what was just published may be for another host.
    pub fn ring(&self, who: Who) {
        self.ring_inbound(who);
        if who != Who::Gateway && self.gateway_flag().load(SeqCst) != 0 {
            self.ring_inbound(Who::Gateway);
        }
    }

    /// Rings `who`'s bell and not the gateway's: for what the gateway itself brought from
    /// another host (ringing it back would only wake it for nothing).
    pub fn ring_inbound(&self, who: Who) {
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
        self.note_control();
        self.ring(Who::Agents);
        for k in 1..=n.clamp(1, MAX_AGENTS) {
            self.ring(Who::Agent(k));
        }
    }

    /// Counts a control message just published for the agents ([`Doorbells::control_news`]).
    pub fn note_control(&self) {
        self.control_counter().fetch_add(1, SeqCst);
    }

    /// How many control messages for the agents were published so far (wrapping): one
    /// published before its count moved is seen by a look at control after the count was read.
    pub fn control_news(&self) -> u32 {
        self.control_counter().load(SeqCst)
    }

    fn control_counter(&self) -> &AtomicU32 {
        // SAFETY: CONTROL_NEWS < SLOTS: a slot inside the mapping, as in `slot`.
        unsafe { &(*self.map.base.add(HEADER).cast::<Slot>().add(CONTROL_NEWS)).rung }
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
    /// The bell's count when the last wait returned (wrapping): the rings this waiter has
    /// seen, for one that counts its answers.
    pub fn count(&self) -> u32 {
        self.last
    }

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
        let bells = Doorbells::create(&d, 4).unwrap();
        let mut bell = bells.bell(Who::Agent(3));
        bells.ring(Who::Agent(3));
        assert!(bell.wait(Duration::from_secs(5)), "rung before the wait");
        let t0 = Instant::now();
        assert!(!bell.wait(Duration::from_millis(30)), "nobody rang");
        assert!(t0.elapsed() >= Duration::from_millis(25));
        // Another bell's ring is not ours.
        bells.ring(Who::Plant);
        assert!(!bell.wait(Duration::from_millis(10)));
        let (other, agents) = Doorbells::open(&d).unwrap(); // as another process would
        assert_eq!(agents, 4);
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

    /// Truth: the count of control messages moves by one for each control message rung to
    /// the agents (directly, or within a stop for everyone), seen by another opener of the
    /// file, and not for the other rings (a frame, a state, a command).
    #[test]
    fn control_for_the_agents_is_counted_and_nothing_else_is() {
        let d = domain("news");
        let bells = Doorbells::create(&d, 4).unwrap();
        let (other, _) = Doorbells::open(&d).unwrap();
        let c0 = other.control_news();
        for who in [Who::Agents, Who::Agent(2), Who::Plant, Who::Supervisor] {
            bells.ring(who);
        }
        assert_eq!(other.control_news(), c0);
        bells.ring_all_agents(4);
        assert_eq!(other.control_news(), c0.wrapping_add(1));
        bells.ring_everyone(4);
        other.note_control();
        assert_eq!(bells.control_news(), c0.wrapping_add(3));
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
        let bells = Doorbells::create(&d, 4).unwrap();
        let woke = Arc::new(AtomicBool::new(false));
        let (mut bell, w) = (bells.bell(Who::Plant), woke.clone());
        let h = std::thread::spawn(move || {
            let t0 = Instant::now();
            let rang = bell.wait_for(3, Duration::from_secs(10));
            w.store(true, SeqCst);
            (rang, t0.elapsed())
        });
        // (the waiter is asleep in the futex before the rings, or the test proves nothing)
        let waiting = |who| bells.slot(who).waiting.load(SeqCst) > 0;
        let t_wait = Instant::now();
        while !waiting(Who::Plant) && t_wait.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(waiting(Who::Plant), "the waiter never waited");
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
        // all three asleep first: a ring before a wait ends it at once, without the one
        // futex wake for every waiter this checks
        let t_wait = Instant::now();
        while bells.slot(Who::Agents).waiting.load(SeqCst) < 3
            && t_wait.elapsed() < Duration::from_secs(5)
        {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(
            bells.slot(Who::Agents).waiting.load(SeqCst),
            3,
            "not all waited"
        );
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
