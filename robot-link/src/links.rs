//! Every robot's link in one run: the command in force of each robot sent at the frame
//! rate, the links tended between frames, the record of what was sent (`fm/link`).

use formation::sim::Plan;
use iceoryx2::port::publisher::Publisher;
use robot_link::config::{LinkParams, RobotsFile};
use robot_link::port::{Change, Link};
use robot_side::robot::Robot;
use std::time::{Duration, Instant};
use wire::{link_state, zero_link, Error, Ipc, LinkV1, OrWire, Services};

pub struct Links {
    /// robot i's link (none without robots.toml: a dry run that only records)
    links: Vec<Option<Robotic>>,
    params: LinkParams,
    publisher: Publisher<Ipc, LinkV1, ()>,
    run: u64,
    last_seq: u32,
    /// when the last frame's commands went out, and whether the robots were told to stop
    /// since (no frame for too long: the robots are blind)
    last_send: Instant,
    idled: bool,
}

/// No frame for this long (wall time): every robot is told to stop, as an agent silent this
/// long would have its robot stopped. (An e-puck2 has no watchdog of its own.)
const BLIND: Duration = Duration::from_millis(200);

struct Robotic {
    link: Link,
    /// it answered once and then fell silent: sent zero until it answers again
    lost: bool,
}

impl Links {
    pub fn open(svc: &Services<'_>, run: u64, file: Option<&RobotsFile>) -> Result<Links, Error> {
        let n = svc.limits.n;
        let links = (1..=n)
            .map(|i| {
                file.and_then(|f| f.robot(i)).map(|cfg| Robotic {
                    link: Link::new(cfg),
                    lost: false,
                })
            })
            .collect();
        Ok(Links {
            links,
            params: file.map(|f| f.link.clone()).unwrap_or_default(),
            publisher: svc.link()?.publisher_builder().create().or_wire("link")?,
            run,
            last_seq: 0,
            last_send: Instant::now(),
            idled: true,
        })
    }

    /// Between frames: replies read, lost robots found (and said in the log), closed
    /// ports opened again when due; with no frame for [`BLIND`], every robot stopped.
    pub fn tend(&mut self) {
        let now = Instant::now();
        if !self.idled && now.duration_since(self.last_send) > BLIND {
            self.idled = true;
            tracing::warn!(blind = ?BLIND, "no frame: every robot told to stop");
            self.stop_all();
        }
        for (i, r) in self.links.iter_mut().enumerate() {
            let Some(r) = r else { continue };
            match r.link.tend(&self.params, now) {
                Change::Lost => {
                    r.lost = true;
                    let why = r.link.why.as_deref().unwrap_or("no answer");
                    tracing::warn!(robot = i + 1, why, "robot lost: told to stop");
                }
                Change::Back => {
                    if r.lost {
                        tracing::info!(robot = i + 1, "robot answers again");
                    }
                    r.lost = false;
                }
                Change::None => {}
            }
        }
    }

    /// Sample k: each robot's command in force (zero for a stopped robot, or one whose link
    /// is lost) sent, and recorded as sent.
    pub fn send(&mut self, plan: &Plan, k: u64, robots: &[Robot]) -> Result<(), Error> {
        let ttl = self.params.ttl_ms;
        self.last_seq = k as u32;
        self.last_send = Instant::now();
        self.idled = false;
        for (i, r) in robots.iter().enumerate() {
            let held = Instant::now();
            let mut rec = zero_link();
            rec.robot = (i + 1) as u32;
            rec.run = self.run;
            rec.seq = k;
            rec.state = if r.stopped {
                link_state::STOPPED
            } else {
                link_state::UP
            };
            if let Some(l) = self.links[i].as_mut() {
                let (mut wheels, _) = l.link.cfg.wheels_for(
                    r.state.cmd.wl,
                    r.state.cmd.wr,
                    plan.robot.wheel_radius,
                    plan.robot.axle_length,
                );
                if r.stopped || l.lost {
                    wheels = [0.0; 2];
                }
                if l.lost || !l.link.connected() {
                    rec.state = link_state::LOST;
                }
                let written = l.link.send(k as u32, wheels, ttl);
                rec.sent = wheels;
                rec.write_ns = written.map_or(0, |t| t.duration_since(held).as_nanos() as u64);
                describe(&l.link, &mut rec);
            } else {
                rec.sent = [r.state.cmd.wl, r.state.cmd.wr];
            }
            self.publisher.send_copy(rec).or_wire("link send")?;
        }
        Ok(())
    }

    /// The last word to every robot: stop now.
    pub fn stop_all(&mut self) {
        let seq = self.last_seq.wrapping_add(1);
        for l in self.links.iter_mut().flatten() {
            l.link.stop(seq);
        }
    }
}

/// What the robot last said, into its record.
fn describe(link: &Link, rec: &mut LinkV1) {
    if let Some(r) = link.last {
        rec.robot_flags = r.flags as u32;
        rec.counts = r.counts;
        rec.battery = r.battery as u32;
    }
    if let Some((seq, d)) = link.echo {
        rec.echo_seq = seq as u64;
        rec.echo_ns = d.as_nanos() as u64;
    }
    rec.bad_frames = link.bad_frames;
}
