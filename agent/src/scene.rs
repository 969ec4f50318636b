//! The camera's whole frame (every robot's pose, `fm/scene`), read when the plan has a
//! safety filter: the filter avoids every robot the camera sees, not only the neighbours.

use formation::safety::{Outcome, SafetyFilter, SafetyParams};
use formation::sim::{apply_safety, frame_pose, Command, FramePose, Measurement, Plan};
use iceoryx2::port::subscriber::Subscriber;
use wire::{Error, Ipc, OrWire, PoseV1, SceneV1, Services, StatusV2};

pub struct Scene {
    sub: Subscriber<Ipc, SceneV1, ()>,
    /// a valid scene of a later sample than the one served (real time: the camera was
    /// already on to the next frame)
    ahead: Option<SceneV1>,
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
            filter: SafetyFilter::default(),
            poses: vec![None; n],
        })
    }

    /// The scene of sample k whose entry of my robot is my own frame's pose (the camera
    /// builds both from one measurement: a scene that disagrees is not the camera's), if it
    /// came (the camera sends it before the robots' frames). Scenes that fail their checks or
    /// disagree are counted as malformed; one of a later sample is kept for it.
    fn of_sample(
        &mut self,
        (k, i, own): (u64, usize, [f64; 3]),
        (run, n, samples): (u64, usize, u64),
        stats: &mut StatusV2,
    ) -> Result<Option<SceneV1>, Error> {
        let mine = |s: &SceneV1| {
            let e = &s.robots[i];
            e.seen == 1 && [e.x, e.y, e.theta].map(f64::to_bits) == own.map(f64::to_bits)
        };
        let mut found = None;
        // a scene kept from an earlier look was checked when it came
        if let Some(s) = self.ahead.take() {
            if s.seq > k {
                self.ahead = Some(s);
            } else if s.seq == k && mine(&s) {
                found = Some(s);
            }
        }
        while let Some(sample) = self.sub.receive().or_wire("scene")? {
            let s: &SceneV1 = &sample;
            if s.validate(run, n, samples).is_err() {
                stats.malformed += 1;
            } else if s.seq > k {
                self.ahead = Some(*s);
            } else if s.seq == k && found.is_none() && mine(s) {
                found = Some(*s);
            } else if s.seq == k {
                stats.malformed += 1;
            }
        }
        Ok(found)
    }

    /// Agent i's command `c` for sample k (its frame `pose`, captured at `kc`) through the
    /// safety filter against the scene of sample k, exactly as `formation::sim`'s kernel
    /// filters it; without that scene the wheels stop (counted as infeasible: nothing is known
    /// of the other robots).
    pub fn filter(
        &mut self,
        plan: &Plan,
        s: &SafetyParams,
        (pose, i): (&PoseV1, usize),
        checks: (u64, usize, u64),
        c: &mut Command<f64>,
        stats: &mut StatusV2,
    ) -> Result<(), Error> {
        let own = [pose.pos[0], pose.pos[1], pose.theta];
        let kc = pose.capture_seq as usize;
        let Some(scene) = self.of_sample((pose.seq, i, own), checks, stats)? else {
            stop(c);
            return Ok(());
        };
        for (j, e) in scene.robots[..plan.n].iter().enumerate() {
            self.poses[j] = (e.seen == 1).then(|| {
                let mut m = Measurement {
                    pos: [0.0; formation::reference::MAX_DIMS],
                    th: e.theta,
                    v: 0.0,
                    vel: [0.0; formation::reference::MAX_DIMS],
                };
                (m.pos[0], m.pos[1]) = (e.x, e.y);
                frame_pose(plan, kc, j, &m)
            });
        }
        apply_safety(plan, s, &mut self.filter, i, &self.poses, c);
        Ok(())
    }
}

/// The wheels stopped by the safety filter.
fn stop(c: &mut Command<f64>) {
    (c.v_cmd, c.omega, c.wl, c.wr) = (0.0, 0.0, 0.0, 0.0);
    c.set_safety(Outcome::Infeasible);
}
