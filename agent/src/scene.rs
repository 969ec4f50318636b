//! The camera's whole frame (every robot's measurement, `fm/scene`): the agent computes its
//! neighbours' errors from it (as in the paper, each robot reads its neighbours' positions
//! and velocities from the camera), and the safety filter avoids every robot in it.

use formation::safety::{Outcome, SafetyFilter, SafetyParams};
use formation::sim::{
    agent_errors, apply_safety, frame_pose, AgentErrors, Command, FramePose, Plan,
};
use iceoryx2::port::subscriber::Subscriber;
use std::time::{Duration, Instant};
use wire::{Bell, Error, Ipc, OrWire, PoseV1, ScenePose, SceneV1, Services, StatusV2};

pub struct Scene {
    sub: Subscriber<Ipc, SceneV1, ()>,
    /// a valid scene of a later sample than the one served (real time: the camera was
    /// already on to the next frame)
    ahead: Option<SceneV1>,
    /// the scene of the sample being served, once found
    current: Option<SceneV1>,
    filter: SafetyFilter,
    poses: Vec<Option<FramePose<f64>>>,
}

impl Scene {
    pub fn open(svc: &Services<'_>, n: usize) -> Result<Scene, Error> {
        Ok(Scene {
            sub: svc
                .scene()?
                .subscriber_builder()
                .create()
                .or_wire("scene")?,
            ahead: None,
            current: None,
            filter: SafetyFilter::default(),
            poses: vec![None; n],
        })
    }

    /// Finds the scene of my frame `pose` (robot i's), waiting for it at the agents' bell
    /// until `deadline` from now: on one host it is already there (the camera sends it before
    /// the frames); from another host it may come after my frame. Without it, nothing is
    /// known of the other robots for this sample.
    pub fn find(
        &mut self,
        (pose, i): (&PoseV1, usize),
        deadline: Duration,
        bell: &mut Bell,
        checks: (u64, usize, u64),
        stats: &mut StatusV2,
    ) -> Result<bool, Error> {
        self.current = None;
        if self.ahead.as_ref().is_some_and(|s| s.seq == pose.seq) {
            self.current = self.ahead.take().filter(|s| s.robots[i].is_of(pose));
        }
        let until = Instant::now() + deadline;
        loop {
            self.take(Some((pose, i)), checks, stats)?;
            let now = Instant::now();
            if self.current.is_some() || now >= until {
                return Ok(self.current.is_some());
            }
            bell.wait((until - now).min(Duration::from_millis(2)));
            stats.wakes += 1;
        }
    }

    /// Takes the scenes that came: with `mine: Some((pose, i))`, the one of my frame's sample
    /// whose entry of my robot is my own frame (the camera builds both from one measurement:
    /// a scene that disagrees is not the camera's) becomes the current one. Scenes that fail
    /// their checks or disagree are counted as malformed; one of a later sample is kept for
    /// it. Without `mine` (before a frame: the warm-up), only a later one is kept.
    pub fn take(
        &mut self,
        mine: Option<(&PoseV1, usize)>,
        (run, n, samples): (u64, usize, u64),
        stats: &mut StatusV2,
    ) -> Result<(), Error> {
        let k = mine.map(|(p, _)| p.seq);
        while let Some(sample) = self.sub.receive().or_wire("scene")? {
            let s: &SceneV1 = &sample;
            if s.validate(run, n, samples).is_err() {
                stats.malformed += 1;
            } else if k.is_none_or(|k| s.seq > k) {
                self.ahead = Some(*s);
            } else if let Some((pose, i)) = mine.filter(|(p, _)| s.seq == p.seq) {
                match self.current.is_none() && s.robots[i].is_of(pose) {
                    true => self.current = Some(*s),
                    false => stats.malformed += 1,
                }
            }
        }
        Ok(())
    }

    /// Robot j's errors (eq. 5, 6) from its entry of the scene found, as robot j's own agent
    /// computes them from its frame; None without a scene or when j is not in it.
    pub fn errors_of(&self, plan: &Plan, j: usize) -> Option<AgentErrors<f64>> {
        let e: &ScenePose = &self.current.as_ref()?.robots[j];
        (e.seen == 1).then(|| agent_errors(plan, e.capture_seq as usize, j, &e.measurement()))
    }

    /// Agent i's command `c` for sample k (its frame `pose`, captured at `kc`) through the
    /// safety filter against the scene found, exactly as `formation::sim`'s kernel filters
    /// it; without that scene the wheels stop (counted as infeasible: nothing is known of the
    /// other robots).
    pub fn filter(
        &mut self,
        plan: &Plan,
        s: &SafetyParams,
        (pose, i): (&PoseV1, usize),
        c: &mut Command<f64>,
    ) {
        let kc = pose.capture_seq as usize;
        let Some(scene) = &self.current else {
            stop(c);
            return;
        };
        for (j, e) in scene.robots[..plan.n].iter().enumerate() {
            self.poses[j] = (e.seen == 1).then(|| frame_pose(plan, kc, j, &e.measurement()));
        }
        apply_safety(plan, s, &mut self.filter, i, &self.poses, c);
    }
}

/// The wheels stopped by the safety filter.
fn stop(c: &mut Command<f64>) {
    (c.v_cmd, c.omega, c.wl, c.wr) = (0.0, 0.0, 0.0, 0.0);
    c.set_safety(Outcome::Infeasible);
}
