//! The camera's whole frame (every robot's measurement, `fm/scene`): the agent computes its
//! neighbours' errors from it (as in the paper, each robot reads its neighbours' positions
//! and velocities from the camera), and the safety filter avoids every robot in it.

use formation::safety::{Outcome, SafetyFilter, SafetyParams};
use formation::sim::{
    agent_errors, apply_safety, frame_pose, AgentErrors, Command, FramePose, Plan,
};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::sample::Sample;
use std::time::{Duration, Instant};
use wire::{Bell, Error, Ipc, OrWire, PoseV1, ScenePose, SceneV1, Services, StatusV3};

/// A scene as the camera's publisher wrote it: read in place (it is a few kB), never copied.
type SceneSample = Sample<Ipc, SceneV1, ()>;

pub struct Scene {
    sub: Subscriber<Ipc, SceneV1, ()>,
    /// a scene (its header checked) of a later sample than the one served (real time: the
    /// camera was already on to the next frame)
    ahead: Option<SceneSample>,
    /// the scene of the sample being served, once found
    current: Option<SceneSample>,
    filter: SafetyFilter,
    poses: Vec<Option<FramePose<f64>>>,
    /// whether every entry is used (the safety filter avoids every robot), or only mine and
    /// my neighbours'
    uses_all: bool,
}

/// Robot i's frame, and the neighbours whose entries of the scene robot i's agent uses.
pub type Mine<'a> = (&'a PoseV1, usize, &'a [(usize, f64)]);

impl Scene {
    pub fn open(svc: &Services<'_>, n: usize, uses_all: bool) -> Result<Scene, Error> {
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
            uses_all,
        })
    }

    /// Finds the scene of my frame `pose` (robot i's), waiting for it at the agents' bell
    /// until `until`: on one host it is already there (the camera sends it before
    /// the frames); from another host it may come after my frame. Without it, nothing is
    /// known of the other robots for this sample.
    pub fn find(
        &mut self,
        mine: Mine<'_>,
        until: Instant,
        bell: &mut Bell,
        checks: (u64, usize, u64),
        stats: &mut StatusV3,
    ) -> Result<bool, Error> {
        self.current = None;
        if self.ahead.as_ref().is_some_and(|s| s.seq == mine.0.seq) {
            let s = self.ahead.take().expect("just looked");
            self.current = self.accept(s, mine, stats);
        }
        loop {
            self.take(Some(mine), checks, stats)?;
            if self.current.is_some() {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= until {
                return Ok(false);
            }
            bell.wait((until - now).min(Duration::from_millis(2)));
            stats.wakes += 1;
        }
    }

    /// Takes the scenes that came: with `mine`, the one of my frame's sample whose entry of my
    /// robot is my own frame (the camera builds both from one measurement: a scene that
    /// disagrees is not the camera's) and whose entries I use are valid becomes the current
    /// one. Scenes that fail their checks or disagree are counted as malformed; one of a
    /// later sample is kept for it. Without `mine` (before a frame: the warm-up), only a
    /// later one is kept.
    pub fn take(
        &mut self,
        mine: Option<Mine<'_>>,
        (run, n, samples): (u64, usize, u64),
        stats: &mut StatusV3,
    ) -> Result<(), Error> {
        let k = mine.map(|(p, _, _)| p.seq);
        while let Some(sample) = self.sub.receive().or_wire("scene")? {
            if sample.validate_header(run, n, samples).is_err() {
                stats.malformed += 1;
            } else if k.is_none_or(|k| sample.seq > k) {
                self.ahead = Some(sample);
            } else if let Some(m) = mine.filter(|(p, _, _)| sample.seq == p.seq) {
                match self.current.is_none() {
                    true => self.current = self.accept(sample, m, stats),
                    false => stats.malformed += 1,
                }
            }
        }
        Ok(())
    }

    /// The scene `s` of my frame's sample (its header checked), if [`judge`] says use it.
    /// A scene refused is counted as malformed, whether it came before my frame (kept ahead)
    /// or after it: the camera's own scene always agrees with my frame (both are one
    /// measurement), so one that disagrees or holds an invalid entry is not the camera's.
    fn accept(&self, s: SceneSample, mine: Mine<'_>, stats: &mut StatusV3) -> Option<SceneSample> {
        match judge(&s, mine, self.uses_all) {
            Verdict::Use => return Some(s),
            Verdict::Disagrees | Verdict::BadEntry => stats.malformed += 1,
        }
        None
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

/// What an agent makes of a scene of its frame's sample whose header was checked.
#[derive(Debug, PartialEq)]
enum Verdict {
    Use,
    /// its entry of my robot is not my frame's measurement: not the camera's scene
    Disagrees,
    /// an entry I use is not one a camera could send
    BadEntry,
}

/// Whether robot i's agent uses scene `s`: its entry of my robot must be my frame's
/// measurement, bit for bit, and the entries I use valid (every robot's with the safety
/// filter, `uses_all`; else my neighbours'). An agent checks those only: the others are not
/// its business, and each agent that uses one checks it.
fn judge(s: &SceneV1, (pose, i, neighbours): Mine<'_>, uses_all: bool) -> Verdict {
    if !s.robots[i].is_of(pose) {
        return Verdict::Disagrees;
    }
    let ok = |j: usize| s.check_entry(j).is_ok();
    let valid = match uses_all {
        true => (0..s.n as usize).all(ok),
        false => neighbours.iter().all(|&(j, _)| ok(j)),
    };
    match valid {
        true => Verdict::Use,
        false => Verdict::BadEntry,
    }
}

/// The wheels stopped by the safety filter.
fn stop(c: &mut Command<f64>) {
    (c.v_cmd, c.omega, c.wl, c.wr) = (0.0, 0.0, 0.0, 0.0);
    c.set_safety(Outcome::Infeasible);
}

#[cfg(test)]
mod tests {
    use super::*;
    use wire::zero_pose;

    /// Truth: the rule of `judge`, case by case on a scene built from four frames: robot 2's
    /// agent (index 1) with neighbour 1 (index 0) uses a scene whose entry 2 is its frame,
    /// whatever entries it does not use hold, and refuses one with a bad entry it uses (a
    /// neighbour's, or any with the safety filter) or with an entry 2 one bit off its frame.
    #[test]
    fn an_agent_uses_a_scene_when_its_own_entry_and_the_entries_it_uses_are_right() {
        let mut frames = vec![zero_pose(); 4];
        for (i, f) in frames.iter_mut().enumerate() {
            (f.robot, f.seq, f.seen, f.pos[0], f.theta) = (i as u32 + 1, 7, 1, i as f64, 0.5);
        }
        let good = SceneV1::of_frames(5, 7, &frames);
        let nb = [(0, 1.0)];
        let mine = (&frames[1], 1, &nb[..]);
        assert_eq!(judge(&good, mine, false), Verdict::Use);
        assert_eq!(judge(&good, mine, true), Verdict::Use);
        let mut s = good;
        s.robots[3].pos[0] = f64::NAN; // robot 4: not my neighbour
        assert_eq!(judge(&s, mine, false), Verdict::Use);
        assert_eq!(judge(&s, mine, true), Verdict::BadEntry);
        let mut s = good;
        s.robots[0].seen = 2; // my neighbour's
        assert_eq!(judge(&s, mine, false), Verdict::BadEntry);
        let mut s = good;
        s.robots[1].theta = f64::from_bits(0.5f64.to_bits() + 1);
        assert_eq!(judge(&s, mine, false), Verdict::Disagrees);
    }
}
