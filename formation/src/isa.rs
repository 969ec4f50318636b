//! The vector instructions the gain search's kernel runs on, chosen at run time: the widest
//! this CPU has, so that a portable build (SSE2 on x86-64) still fills an AVX2 or AVX-512
//! core's registers. Every choice gives the same bits: the kernel has no fused multiply-add
//! (Rust does not contract `a * b + c`, and FMA is not enabled), and its other operations
//! (add, subtract, multiply, divide, square root, compare, select) are exactly rounded in
//! every instruction set.
//!
//! Reading which instructions the CPU has (CPUID) is neither I/O nor a clock: the crate stays
//! pure, and the choice cannot change a result.

/// An instruction set the kernel can be compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// what the build targets (SSE2 for the default x86-64 build; more with
    /// `-C target-cpu=native`)
    Build,
    /// x86-64 with AVX2: 4 doubles a register
    Avx2,
    /// x86-64 with AVX-512F: 8 doubles a register
    Avx512,
}

impl Isa {
    /// Every set, narrowest first.
    pub const ALL: [Isa; 3] = [Isa::Build, Isa::Avx2, Isa::Avx512];

    /// Whether this CPU runs it.
    pub fn available(self) -> bool {
        match self {
            Isa::Build => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The widest this CPU runs.
    pub fn best() -> Isa {
        *Isa::ALL
            .iter()
            .rev()
            .find(|i| i.available())
            .expect("the build's own is always available")
    }

    /// The name shown in messages (`AVX2`, `AVX-512`, or the build's own).
    pub fn name(self) -> &'static str {
        match self {
            Isa::Build => "the build's",
            Isa::Avx2 => "AVX2",
            Isa::Avx512 => "AVX-512",
        }
    }
}
