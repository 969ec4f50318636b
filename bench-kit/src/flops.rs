//! The sweep kernel against the vector peak of this machine's cores: how many floating-point
//! operations one closed-loop step of one simulation takes (counted, by running the kernel
//! on a [`Counted`] lane that counts every operation it is asked for), how fast the kernel
//! runs them, and what the cores could do at most with the instructions the build uses.

use formation::isa::Isa;
use formation::lane::Lane;
use std::cell::Cell;
use std::ops::{Add, Div, Mul, Neg, Sub};

thread_local! {
    /// [arithmetic (+ - * / sqrt), the other floating-point vector operations (neg, abs,
    /// min, max, compare, select)] counted on this thread so far
    static OPS: Cell<[u64; 2]> = const { Cell::new([0; 2]) };
}

fn count(kind: usize) {
    OPS.with(|c| {
        let mut v = c.get();
        v[kind] += 1;
        c.set(v);
    });
}

/// The counts so far: (arithmetic, other) operations.
pub fn counted() -> (u64, u64) {
    let v = OPS.with(|c| c.get());
    (v[0], v[1])
}

/// One f64 that counts the operations done on it: the kernel run on it performs, in the
/// same order, the operations each of `Lanes<N>`'s lanes performs (the kernel has no
/// branches on lane values: it selects).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Counted(pub f64);

const ARITH: usize = 0;
const OTHER: usize = 1;

macro_rules! binary {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for Counted {
            type Output = Counted;
            fn $f(self, o: Counted) -> Counted {
                count(ARITH);
                Counted(self.0 $op o.0)
            }
        }
    };
}
binary!(Add, add, +);
binary!(Sub, sub, -);
binary!(Mul, mul, *);
binary!(Div, div, /);

impl Neg for Counted {
    type Output = Counted;
    fn neg(self) -> Counted {
        count(OTHER);
        Counted(-self.0)
    }
}

impl Lane for Counted {
    type Mask = bool;
    const WIDTH: usize = 1;
    fn splat(x: f64) -> Self {
        Counted(x)
    }
    fn sqrt(self) -> Self {
        count(ARITH);
        Counted(self.0.sqrt())
    }
    fn abs(self) -> Self {
        count(OTHER);
        Counted(self.0.abs())
    }
    fn lt(self, o: Self) -> bool {
        count(OTHER);
        self.0 < o.0
    }
    fn select(mask: bool, a: Self, b: Self) -> Self {
        count(OTHER);
        if mask {
            a
        } else {
            b
        }
    }
    fn mask_or(a: bool, b: bool) -> bool {
        a | b
    }
    fn mask_to_unit(mask: bool) -> Self {
        count(OTHER);
        Counted(if mask { 1.0 } else { 0.0 })
    }
    fn max(self, o: Self) -> Self {
        count(OTHER);
        if self.0 > o.0 {
            self
        } else {
            o
        }
    }
    fn min(self, o: Self) -> Self {
        count(OTHER);
        if self.0 < o.0 {
            self
        } else {
            o
        }
    }
    fn lane(self, _l: usize) -> f64 {
        self.0
    }
    fn set_lane(&mut self, _l: usize, x: f64) {
        self.0 = x;
    }
    fn set_mask_lane(m: &mut bool, _l: usize, b: bool) {
        *m = b;
    }
}

/// The f64 lanes of a register of `isa`, and its name.
pub fn isa_lanes(isa: Isa) -> (usize, &'static str) {
    match isa {
        Isa::Build => build_lanes(),
        Isa::Avx2 => (4, "AVX2"),
        Isa::Avx512 => (8, "AVX-512"),
    }
}

/// The vector width, in f64 lanes, of the instructions this build was compiled for.
pub fn build_lanes() -> (usize, &'static str) {
    if cfg!(target_feature = "avx512f") {
        (8, "AVX-512")
    } else if cfg!(target_feature = "avx") {
        (4, "AVX")
    } else {
        (2, "SSE2")
    }
}

/// The clock a core runs at now, GHz, measured: a chain of dependent integer additions
/// retires one a cycle on every x86-64 core (an addition's latency is one cycle), so
/// additions per nanosecond are the clock, turbo included, which the nominal clock of
/// /proc/cpuinfo is not (2.6 GHz there against 3.4 measured on an EPYC VM). The best of five
/// chains of 0.4 billion (about 0.1 s each), the machine's other work slowing it only down.
#[cfg(target_arch = "x86_64")]
pub fn measured_clock_ghz() -> Option<f64> {
    const ROUNDS: u64 = 50_000_000;
    let mut best = 0.0f64;
    for _ in 0..5 {
        let mut x = 0u64;
        let t = std::time::Instant::now();
        for _ in 0..ROUNDS {
            // SAFETY: register arithmetic only, no memory, no flags relied on.
            unsafe {
                std::arch::asm!(
                    "add {0}, 1", "add {0}, 1", "add {0}, 1", "add {0}, 1",
                    "add {0}, 1", "add {0}, 1", "add {0}, 1", "add {0}, 1",
                    inout(reg) x,
                    options(nomem, nostack),
                );
            }
        }
        let ns = t.elapsed().as_nanos() as f64;
        std::hint::black_box(x);
        best = best.max(8.0 * ROUNDS as f64 / ns);
    }
    Some(best)
}

/// Not measured off x86-64.
#[cfg(not(target_arch = "x86_64"))]
pub fn measured_clock_ghz() -> Option<f64> {
    None
}

/// The cores' nominal clock, GHz, from /proc/cpuinfo ("@ 2.00GHz" in the model name, else the
/// first "cpu MHz").
pub fn clock_ghz() -> Option<f64> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let named = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.rsplit_once('@'))
        .and_then(|(_, f)| f.trim().strip_suffix("GHz")?.trim().parse().ok());
    named.or_else(|| {
        info.lines()
            .find(|l| l.starts_with("cpu MHz"))
            .and_then(|l| l.split(':').nth(1)?.trim().parse::<f64>().ok())
            .map(|mhz| mhz / 1e3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: counted by hand. sin_cos's reduction and kernels are written out in lane.rs;
    /// here a plain expression: (a * b + c) / d is three operations, |x| and max one other
    /// each.
    #[test]
    fn counts_what_is_done() {
        let before = counted();
        let (a, b, c, d) = (Counted(2.0), Counted(3.0), Counted(1.0), Counted(7.0));
        let r = (a * b + c) / d;
        assert_eq!(r.0, 1.0);
        let m = (-r).abs().max(Counted(0.5));
        assert_eq!(m.0, 1.0);
        let after = counted();
        assert_eq!((after.0 - before.0, after.1 - before.1), (3, 3));
        assert_eq!(Counted(2.0).min(Counted(1.0)).0, 1.0);
    }
}
