//! What crosses between hosts, byte for byte: a payload's bytes without their trailing zeros
//! (a scene of 4 robots is not sent with the 60 empty entries of the 64 it has room for), and
//! on arrival the same checks its local readers make.

use std::fmt::Debug;
use wire::{CommandV3, ControlV1, Malformed, PlanV1, PlanWire, PoseV1, SceneV1, StateV1, StatusV3};

/// What a payload from another host is checked against: the run it must be of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunContext {
    pub run: u64,
    pub n: usize,
    pub samples: u64,
    pub max_wheel_speed: f64,
}

impl RunContext {
    pub fn of(plan: &PlanWire) -> Result<RunContext, Malformed> {
        let exp = plan.experiment()?;
        Ok(RunContext {
            run: plan.run,
            n: exp.n,
            samples: exp.samples as u64,
            max_wheel_speed: exp.robot.max_wheel_speed,
        })
    }
}

/// A payload carried between hosts. Every implementor is `#[repr(C)]` of integers and floats
/// only, with no implicit padding (`tests::no_payload_has_hidden_padding`): any bytes are a
/// value of it, and all of its bytes are initialised.
pub trait Carried: Copy + Debug + iceoryx2::prelude::ZeroCopySend + 'static {
    /// The checks its local readers make ([`RunContext`] from the plan).
    fn check(&self, ctx: &RunContext) -> Result<(), Malformed>;
    /// The robot a per-robot payload is of (it must be its service's: `pose/3` robot 3's).
    fn robot(&self) -> Option<u32> {
        None
    }
}

impl Carried for PoseV1 {
    fn check(&self, c: &RunContext) -> Result<(), Malformed> {
        self.validate(c.run, c.n, c.samples)
    }
    fn robot(&self) -> Option<u32> {
        Some(self.robot)
    }
}
impl Carried for StateV1 {
    fn check(&self, c: &RunContext) -> Result<(), Malformed> {
        self.validate(c.run, c.n, c.samples)
    }
    fn robot(&self) -> Option<u32> {
        Some(self.robot)
    }
}
impl Carried for SceneV1 {
    fn check(&self, c: &RunContext) -> Result<(), Malformed> {
        self.validate(c.run, c.n, c.samples)
    }
}
impl Carried for CommandV3 {
    fn check(&self, c: &RunContext) -> Result<(), Malformed> {
        self.validate(c.run, c.n, c.max_wheel_speed)
    }
}
impl Carried for StatusV3 {
    fn check(&self, c: &RunContext) -> Result<(), Malformed> {
        self.validate(c.run)
    }
}
impl Carried for ControlV1 {
    /// Control of this run; `ctl` sends run 0 ("whatever runs"), which its readers take too.
    fn check(&self, c: &RunContext) -> Result<(), Malformed> {
        let run = if self.run == 0 { 0 } else { c.run };
        self.decode(run, c.n).map(|_| ())
    }
}
impl Carried for PlanV1 {
    /// Any plan that decodes (a plan is how a host learns the run).
    fn check(&self, _: &RunContext) -> Result<(), Malformed> {
        PlanWire::decode(self).map(|_| ())
    }
}

/// The bytes of `v` to send: all of them up to the last that is not zero.
pub fn to_bytes<T: Carried>(v: &T) -> &[u8] {
    // SAFETY: T is plain data without padding (the trait's contract): every byte is
    // initialised, and the slice lives as long as the borrow of v.
    let all = unsafe {
        std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>())
    };
    let used = all.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    &all[..used]
}

/// The value of bytes from [`to_bytes`] (the rest zero), or why not: longer than the payload.
pub fn from_bytes<T: Carried>(bytes: &[u8]) -> Result<T, Malformed> {
    let size = std::mem::size_of::<T>();
    if bytes.len() > size {
        return Err(Malformed(format!(
            "{} bytes for a payload of {size}",
            bytes.len()
        )));
    }
    let mut v = std::mem::MaybeUninit::<T>::zeroed();
    // SAFETY: at most size bytes into a zeroed T; any bytes are a valid T (the trait's
    // contract).
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), v.as_mut_ptr().cast::<u8>(), bytes.len());
        Ok(v.assume_init())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;
    use wire::{phase, zero_command, zero_control, zero_pose, zero_status, MAX_AGENTS, PLAN_BYTES};

    /// Truth: each payload's size is the sum of its fields' sizes, written out by hand from
    /// the struct definitions; a field added with implicit padding breaks it.
    #[test]
    fn no_payload_has_hidden_padding() {
        let (u32_, u64_, f64_, v4) = (4, 8, 8, 32);
        assert_eq!(
            size_of::<PoseV1>(),
            2 * u32_ + 3 * u64_ + f64_ + 2 * u32_ + v4 + 2 * f64_ + v4 + f64_ + v4
        );
        assert_eq!(
            size_of::<StateV1>(),
            2 * u32_ + 2 * u64_ + 2 * u32_ + 4 * v4
        );
        assert_eq!(
            size_of::<SceneV1>(),
            2 * u32_ + 2 * u64_ + MAX_AGENTS * (2 * u32_ + u64_ + v4 + 2 * f64_ + v4)
        );
        assert_eq!(
            size_of::<CommandV3>(),
            2 * u32_ + 2 * u64_ + 2 * u32_ + v4 + 4 * f64_ + 4 * u32_ + 3 * u64_
        );
        assert_eq!(
            size_of::<StatusV3>(),
            4 * u32_ + 2 * u64_ + 4 * u32_ + 4 * u64_ + f64_ + u64_ + phase::COUNT * u64_ + u64_
        );
        assert_eq!(
            size_of::<ControlV1>(),
            2 * u32_ + 3 * u64_ + 4 * u32_ + MAX_AGENTS * MAX_AGENTS * f64_
        );
        assert_eq!(size_of::<PlanV1>(), 2 * u32_ + u64_ + PLAN_BYTES);
    }

    fn round_trip<T: Carried>(v: T) -> T {
        from_bytes::<T>(to_bytes(&v)).unwrap()
    }

    /// Truth: a payload comes back bit for bit (its bytes compared), trailing zeros included.
    #[test]
    fn payloads_round_trip_without_their_trailing_zeros() {
        let mut p = zero_pose();
        p.robot = 3;
        p.hint_u = [0.0; 4];
        p.pos = [1.5, -2.0, 0.0, 0.0];
        let q = round_trip(p);
        assert_eq!(to_bytes(&q), to_bytes(&p));
        assert_eq!((q.robot, q.pos), (3, p.pos));
        let mut c = zero_command();
        c.t_ns = [0, 0, 7 << 56]; // its last byte (little-endian) not zero
        c.pid = 0xdead_beef; // the sender by which the plant knows a new agent
        assert_eq!(to_bytes(&c).len(), size_of::<CommandV3>());
        let back = round_trip(c);
        assert_eq!((back.t_ns, back.pid), ([0, 0, 7 << 56], 0xdead_beef));
        let s = zero_status();
        assert_eq!(to_bytes(&round_trip(s)), to_bytes(&s));
        // the control's 32 KiB adjacency, empty: only its header crosses
        let k = zero_control();
        assert!(to_bytes(&k).len() <= 8);
        assert!(from_bytes::<PoseV1>(&[1u8; size_of::<PoseV1>() + 1]).is_err());
    }
}
