//! Control messages as their readers take them: one decoding and one check of a
//! [`ControlV1`] for every process, and a reader that drains a control subscription.

use crate::msg::{control_op, ControlV1, Malformed};
use crate::services::{Error, OrWire, Services};
use crate::topology::control_topology;
use crate::{Ipc, WIRE_VERSION};
use formation::topology::Topology;
use iceoryx2::port::subscriber::Subscriber;

/// What a control message asks of a process of this run.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    /// every process of the domain exits
    Stop,
    /// `ctl` asks for this topology; the pose source assigns it a sample and republishes it
    /// as a switch with the same `request` (by which `ctl` knows its answer)
    TopologyRequest {
        /// the request's unique id ([`ControlV1::request`])
        request: u64,
        /// the topology asked for
        topology: Topology,
    },
    /// a topology in force from sample `from_seq` on, as the pose source assigned it
    Topology {
        /// the first sample it is in force for
        from_seq: u64,
        /// the topology in force from then on
        topology: Topology,
    },
    /// robot `robot`'s agent is being (re)started: the plant waits for it again
    Expect {
        /// the robot, from 1
        robot: usize,
    },
    /// an operation this version does not act on
    Other,
}

impl ControlV1 {
    /// The message for a process of run `run` with n robots. A message of another version
    /// or run is malformed (run 0: `ctl`, which may not know the run), as is a topology for
    /// another n or a robot outside 1..=n.
    pub fn decode(&self, run: u64, n: usize) -> Result<Control, Malformed> {
        if self.version != WIRE_VERSION {
            return Err(Malformed(format!(
                "control: wire version {} (expected {WIRE_VERSION})",
                self.version
            )));
        }
        if self.run != run && self.run != 0 {
            return Err(Malformed(format!(
                "control: run {} is not this run ({run})",
                self.run
            )));
        }
        let topology = || match control_topology(self)? {
            _ if self.n as usize != n => Err(Malformed(format!(
                "control: a topology for {} robots, this run has {n}",
                self.n
            ))),
            t => Ok(t),
        };
        Ok(match self.op {
            control_op::STOP => Control::Stop,
            control_op::TOPOLOGY_REQUEST => Control::TopologyRequest {
                request: self.request,
                topology: topology()?,
            },
            control_op::TOPOLOGY => Control::Topology {
                from_seq: self.from_seq,
                topology: topology()?,
            },
            control_op::EXPECT if self.robot >= 1 && self.robot as usize <= n => Control::Expect {
                robot: self.robot as usize,
            },
            control_op::EXPECT => {
                return Err(Malformed(format!(
                    "control: robot {} outside 1..={n}",
                    self.robot
                )))
            }
            _ => Control::Other,
        })
    }
}

/// Reads a control subscription as one process of a run takes it.
pub struct ControlReader {
    /// the subscription to `fm/control`
    pub sub: Subscriber<Ipc, ControlV1, ()>,
    /// the run it reads for (a message of another run is malformed)
    pub run: u64,
    /// the run's number of robots (a topology for another n is malformed)
    pub n: usize,
}

impl ControlReader {
    /// A reader of the domain's control service for a process of run `run`.
    pub fn open(svc: &Services<'_>, run: u64) -> Result<ControlReader, Error> {
        Ok(ControlReader {
            sub: svc
                .control()?
                .subscriber_builder()
                .create()
                .or_wire("control")?,
            run,
            n: svc.limits.n,
        })
    }

    /// The next message, decoded (`Ok(None)`: none waiting).
    pub fn next(&self) -> Result<Option<Result<Control, Malformed>>, Error> {
        Ok(self
            .sub
            .receive()
            .or_wire("control")?
            .map(|s| s.decode(self.run, self.n)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::zero_control;
    use crate::topology::topology_control;

    /// Truth: the message's own fields, as `ctl` and the pose source write them.
    #[test]
    fn controls_are_decoded_and_checked() {
        let mut stop = zero_control();
        stop.op = control_op::STOP;
        assert_eq!(stop.decode(7, 4), Ok(Control::Stop)); // run 0: from ctl
        stop.run = 8;
        assert!(stop.decode(7, 4).is_err());
        stop.run = 7;
        stop.version += 1;
        assert!(stop.decode(7, 4).is_err());

        let mut sw = topology_control(&Topology::Ring, 4);
        sw.op = control_op::TOPOLOGY;
        sw.run = 7;
        sw.from_seq = 12;
        let ring = Control::Topology {
            from_seq: 12,
            topology: Topology::Ring,
        };
        assert_eq!(sw.decode(7, 4), Ok(ring));
        assert!(sw.decode(7, 5).is_err()); // for another n
        sw.op = control_op::TOPOLOGY_REQUEST;
        sw.request = 99;
        let request = Control::TopologyRequest {
            request: 99,
            topology: Topology::Ring,
        };
        assert_eq!(sw.decode(7, 4), Ok(request));

        let mut ex = zero_control();
        ex.op = control_op::EXPECT;
        ex.robot = 4;
        assert_eq!(ex.decode(7, 4), Ok(Control::Expect { robot: 4 }));
        ex.robot = 5;
        assert!(ex.decode(7, 4).is_err());
        ex.robot = 0;
        assert!(ex.decode(7, 4).is_err());
        ex.op = 99;
        assert_eq!(ex.decode(7, 4), Ok(Control::Other));
    }
}
