//! The publication of a camera frame, in the order the agents rely on, written once for every
//! pose source (the plant's simulated camera and `vision`).
//!
//! The order: the scene first (every robot's measurement in one message: an agent that has
//! its own frame finds the scene of its sample already there, for its neighbours' errors and
//! its safety filter), then each robot's own frame, then one ring of the agents' bell after
//! the last frame (one wake-up system call for all of them).

use crate::msg::{PoseV1, SceneV1};
use crate::services::{Error, OrWire, Services};
use crate::{Doorbells, Ipc, Who};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;

/// The publishers of a frame: the scene and every robot's pose, and the agents' bell.
pub struct FramePublisher {
    poses: Vec<Publisher<Ipc, PoseV1, ()>>,
    scene: Publisher<Ipc, SceneV1, ()>,
    bells: Doorbells,
    run: u64,
}

impl FramePublisher {
    /// The publishers of run `run`'s frames (one per robot of `svc`'s system, and the scene).
    pub fn create(svc: &Services<'_>, bells: &Doorbells, run: u64) -> Result<Self, Error> {
        Ok(FramePublisher {
            poses: svc.pose_publishers()?,
            scene: svc.scene()?.publisher_builder().create().or_wire("scene")?,
            bells: bells.clone(),
            run,
        })
    }

    /// Publishes one frame, `frames[i]` robot i + 1's, all of one sample: the scene, each
    /// robot's frame, one ring. Every send is tried (an agent that lost one message still gets
    /// the rest, and the ring); the first failure is returned.
    pub fn publish(&self, frames: &[PoseV1]) -> Result<(), Error> {
        let mut first = Ok(());
        if let Some(f) = frames.first() {
            let scene = SceneV1::of_frames(self.run, f.seq, frames);
            first = self
                .scene
                .send_copy(scene)
                .map(|_| ())
                .or_wire("scene send");
        }
        for (p, f) in self.poses.iter().zip(frames) {
            let sent = p.send_copy(*f).map(|_| ()).or_wire("pose send");
            first = first.and(sent);
        }
        self.bells.ring(Who::Agents);
        first
    }

    /// Hands the last frame again to agents that subscribed after it went out (a restarted
    /// agent the plant waits for): a publisher gives its history to a new subscriber when it
    /// looks at its connections. `robot` (from 0) names the one robot whose frame is offered
    /// again; `None` offers every robot's.
    pub fn offer_again(&self, robot: Option<usize>) {
        let _ = self.scene.update_connections();
        for (i, p) in self.poses.iter().enumerate() {
            if robot.is_none_or(|r| r == i) {
                let _ = p.update_connections();
            }
        }
        self.bells.ring(Who::Agents);
    }

    /// Looks at every publisher's connections (for agents that came back), ringing no one.
    pub fn refresh(&self) {
        for p in &self.poses {
            let _ = p.update_connections();
        }
        let _ = self.scene.update_connections();
    }
}
