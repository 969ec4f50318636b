//! Where an agent's CPU time goes, per phase of a sample (`wire::phase`).
//!
//! A CPU-clock read is a system call on a virtual machine (microseconds, against tens of
//! nanoseconds for the monotonic clock), and four of them per sample were a measurable part
//! of a sample at 4 agents (README, Speed). So one sample in [`EVERY`] is profiled: its
//! four phases are read, and each counts `EVERY` times, which keeps the per-sample averages
//! the status reports unbiased. The total (`StatusV2::cpu_ns`) is still exact: it is read
//! with the periodic status.

use wire::{cpu_ns, phase, StatusV2};

/// One sample in this many is profiled.
pub const EVERY: u64 = 8;

/// The profile so far: when it started (the first frame), and the last mark's reading.
pub struct Cpu {
    /// CPU time at the first frame: the control loop's cost is counted from there
    pub start: Option<u64>,
    /// the last reading
    last: u64,
    /// the sample being profiled, once the last mark of the sample before it was made
    open: Option<u64>,
    /// what one reading of the CPU clock costs: each phase holds one, which the samples not
    /// profiled do not have
    read_ns: u64,
}

impl Default for Cpu {
    fn default() -> Cpu {
        // The least of several differences between consecutive readings: one reading's cost,
        // as little disturbed by the scheduler as this process can see.
        let mut then = cpu_ns();
        let mut read_ns = u64::MAX;
        for _ in 0..16 {
            let now = cpu_ns();
            read_ns = read_ns.min(now - then);
            then = now;
        }
        Cpu {
            start: None,
            last: 0,
            open: None,
            read_ns,
        }
    }
}

impl Cpu {
    /// Marks the end of `phase` of sample `k`: adds the time since the last mark when sample
    /// `k` is profiled. The last mark of the sample before a profiled one opens it, so that
    /// its first phase (from the end of the last sample to the pose) counts too; a sample
    /// nothing opened (the first one served, or one after a missed frame) is not profiled:
    /// the first sample's start-up, counted `EVERY` times, would swamp the figures.
    pub fn mark(&mut self, stats: &mut StatusV2, k: u64, phase: usize) {
        let opens = phase == phase::COMMAND && (k + 1).is_multiple_of(EVERY);
        let counts = self.open == Some(k);
        if self.start.is_some() && !counts && !opens {
            return;
        }
        let now = cpu_ns();
        self.start.get_or_insert(now);
        if counts {
            let took = (now - self.last).saturating_sub(self.read_ns);
            stats.phase_cpu_ns[phase] += took * EVERY;
        }
        self.open = match (opens, counts && phase != phase::COMMAND) {
            (true, _) => Some(k + 1),
            (false, true) => Some(k),
            (false, false) => None,
        };
        self.last = now;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Burns some CPU, so that a phase that is counted is not zero.
    fn work() {
        let mut x = 1u64;
        for i in 0..200_000u64 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(i));
        }
    }

    fn marks(cpu: &mut Cpu, stats: &mut StatusV2, k: u64) {
        for p in [phase::POSE, phase::SCENE, phase::NEIGHBOURS, phase::COMMAND] {
            work();
            cpu.mark(stats, k, p);
        }
    }

    /// Truth: only samples opened by the last mark of the sample before them, and a multiple
    /// of `EVERY` apart, are profiled; a phase counts `EVERY` times what it took.
    #[test]
    fn only_opened_samples_count() {
        let mut stats = wire::zero_status();
        let mut cpu = Cpu::default();
        for k in 0..8 {
            marks(&mut cpu, &mut stats, k);
        }
        assert_eq!(
            stats.phase_cpu_ns, [0; 4],
            "the first sample served is not profiled"
        );
        marks(&mut cpu, &mut stats, 8);
        let after8 = stats.phase_cpu_ns;
        assert!(
            after8.iter().all(|&x| x > 0 && x % EVERY == 0),
            "{after8:?}"
        );
        for k in 9..15 {
            marks(&mut cpu, &mut stats, k);
        }
        assert_eq!(stats.phase_cpu_ns, after8, "samples 9-14 are not profiled");
        // A frame missed (15 never came): nothing opened sample 16.
        marks(&mut cpu, &mut stats, 16);
        assert_eq!(stats.phase_cpu_ns, after8);
        for k in 17..25 {
            marks(&mut cpu, &mut stats, k);
        }
        assert!(stats.phase_cpu_ns.iter().zip(after8).all(|(&x, y)| x > y));
    }
}
