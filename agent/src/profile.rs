//! Where an agent's CPU time goes, per phase of a sample (`wire::phase`).
//!
//! A CPU-clock read is a system call on a virtual machine (microseconds, against tens of
//! nanoseconds for the monotonic clock), and four of them per sample were a measurable part
//! of a sample at 4 agents (docs/performance.md). So one sample in [`EVERY`] is profiled: its
//! phases are read, and each counts `EVERY` times, which keeps the per-sample averages the
//! status reports unbiased. A profiled sample's first phase (`TO_WAIT`) is counted before
//! its frame is seen: when that frame never comes (a missed sample), that phase stays in the
//! sums with no sample to go with it, a rare and small bias. The agents take their turns
//! (robot i's samples are those with k + i a multiple of `EVERY`), so that a sample carries
//! the readings of an `EVERY`th of the agents instead of every agent's once in `EVERY`
//! samples. The total (`StatusV3::cpu_ns`) is still exact: it is read with the periodic
//! status.

use wire::{cpu_ns, phase, StatusV3};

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
    /// this agent's turn: sample k is profiled when k + turn is a multiple of `EVERY`
    turn: u64,
}

impl Cpu {
    /// The profile of robot `i`'s agent (i from 0), which takes its turn `i`.
    pub fn for_robot(i: usize) -> Cpu {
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
            turn: i as u64 % EVERY,
        }
    }

    /// Marks the end of `phase` of sample `k`: adds the time since the last mark when sample
    /// `k` is profiled. The last mark of the sample before a profiled one opens it, so that
    /// its first phase (from the end of the last sample to the pose) counts too; a sample
    /// nothing opened (the first one served, or one after a missed frame) is not profiled:
    /// the first sample's start-up, counted `EVERY` times, would swamp the figures.
    pub fn mark(&mut self, stats: &mut StatusV3, k: u64, phase: usize) {
        let opens = phase == phase::COMMAND && (k + 1 + self.turn).is_multiple_of(EVERY);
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

    fn marks(cpu: &mut Cpu, stats: &mut StatusV3, k: u64) {
        // in the order a sample makes them (`main.rs`)
        for p in [
            phase::TO_WAIT,
            phase::POSE,
            phase::SCENE,
            phase::NEIGHBOURS,
            phase::COMMAND,
        ] {
            work();
            cpu.mark(stats, k, p);
        }
    }

    /// Truth: only samples opened by the last mark of the sample before them, and a multiple
    /// of `EVERY` apart, are profiled; a phase counts `EVERY` times what it took.
    #[test]
    fn only_opened_samples_count() {
        let mut stats = wire::zero_status();
        let mut cpu = Cpu::for_robot(0);
        for k in 0..8 {
            marks(&mut cpu, &mut stats, k);
        }
        assert_eq!(
            stats.phase_cpu_ns,
            [0; phase::COUNT],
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

    /// Truth: robot i's turn. Robot 3 (i = 2) profiles the samples k with k + 2 a multiple of
    /// 8: sample 6, not 8; and of any 8 robots, each sample is profiled by exactly one.
    #[test]
    fn the_agents_take_turns() {
        let mut stats = wire::zero_status();
        let mut cpu = Cpu::for_robot(2);
        for k in 0..6 {
            marks(&mut cpu, &mut stats, k);
        }
        assert_eq!(
            stats.phase_cpu_ns,
            [0; phase::COUNT],
            "samples 0-5 are not robot 3's"
        );
        marks(&mut cpu, &mut stats, 6);
        let after6 = stats.phase_cpu_ns;
        assert!(after6.iter().all(|&x| x > 0), "{after6:?}");
        marks(&mut cpu, &mut stats, 7);
        marks(&mut cpu, &mut stats, 8);
        assert_eq!(stats.phase_cpu_ns, after6, "sample 8 is robot 1's");
        // Eight robots' profiles over the same samples: each sample after the first (which
        // nothing opened) is profiled by exactly one of them.
        let mut robots: Vec<_> = (0..8)
            .map(|i| (Cpu::for_robot(i), wire::zero_status()))
            .collect();
        for k in 0..18u64 {
            let before: Vec<_> = robots.iter().map(|r| r.1.phase_cpu_ns).collect();
            for (cpu, stats) in robots.iter_mut() {
                marks(cpu, stats, k);
            }
            let profiled = robots
                .iter()
                .zip(&before)
                .filter(|(r, b)| r.1.phase_cpu_ns != **b);
            assert_eq!(profiled.count(), (k >= 1) as usize, "sample {k}");
        }
    }
}
