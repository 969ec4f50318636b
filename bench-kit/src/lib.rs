//! The instruments and peers of `supervisor`'s benchmarks, none of which needs the
//! supervisor itself: what a figure is measured against, and how.
//!
//! - [`udp`]: the control loop's tick pattern over UDP on 127.0.0.1, one thread per agent
//!   (the peer `supervisor bench` runs beside the process runtime), and a thread's wake-up.
//! - [`wake`]: one wake-up of a waiting thread with the runtime's doorbells against
//!   iceoryx2's event service (socket-based and semaphore-based).
//! - [`floor`]: the floor of the runtime's shape: rounds of n bare wake-ups, the waiters as n
//!   threads and as n processes (each the calling binary run as `bench-waiter --domain D`,
//!   which must call [`floor::waiter_process`]).
//! - [`flops`]: a lane that counts the sweep kernel's operations, and the cores' vector peak.
//! - [`safety`]: `supervisor bench-safety`, the safety filter against the KKT enumeration of
//!   its QP.

pub mod floor;
pub mod flops;
pub mod safety;
pub mod udp;
pub mod wake;

/// Any error of a benchmark.
pub type Error = Box<dyn std::error::Error>;
