//! With `--robots`: what `robot-link` sent each robot and what the robot said back, streamed
//! into `link.csv` as it arrives (one row per robot per sample, flushed each sample), and the
//! link's events (`robot-link-lost`, `robot-link-back`).

use super::recorder::Events;
use serde_json::json;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use wire::{link_state, LinkV1};

use crate::Error;

/// The columns of link.csv (docs/file-formats.md, "link.csv", says what each means).
pub const LINK_HEADER: &str = "t,robot,seq,link_state,sent_wl,sent_wr,robot_flags,counts_l,counts_r,battery,bad_frames,write_us,echo_us,echo_seq\n";

pub struct LinkLog {
    csv: BufWriter<File>,
    run: u64,
    n: usize,
    samples: u64,
    rate_hz: f64,
    /// each robot's last state, for the events
    state: Vec<u32>,
    pub malformed: u64,
}

impl LinkLog {
    pub fn create(
        dir: &Path,
        run: u64,
        n: usize,
        samples: u64,
        rate_hz: f64,
    ) -> Result<LinkLog, Error> {
        let mut csv = BufWriter::new(File::create(dir.join("link.csv"))?);
        csv.write_all(LINK_HEADER.as_bytes())?;
        Ok(LinkLog {
            csv,
            run,
            n,
            samples,
            rate_hz,
            state: vec![link_state::UP; n],
            malformed: 0,
        })
    }

    /// One record of the link: its row, and an event when a robot's link is lost or back;
    /// false if it was malformed (dropped).
    pub fn take(&mut self, l: &LinkV1, events: &mut Events) -> Result<bool, Error> {
        if l.validate(self.run, self.n, self.samples).is_err() {
            self.malformed += 1;
            return Ok(false);
        }
        let t = l.seq as f64 / self.rate_hz;
        let i = l.robot as usize - 1;
        let was = std::mem::replace(&mut self.state[i], l.state);
        if was != link_state::LOST && l.state == link_state::LOST {
            events.link(json!({"t": t, "kind": "robot-link-lost", "robot": l.robot}));
        } else if was == link_state::LOST && l.state != link_state::LOST {
            events.link(json!({"t": t, "kind": "robot-link-back", "robot": l.robot}));
        }
        writeln!(
            self.csv,
            "{t},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            l.robot,
            l.seq,
            ["up", "lost", "stopped"][l.state as usize],
            l.sent[0],
            l.sent[1],
            l.robot_flags,
            l.counts[0],
            l.counts[1],
            l.battery,
            l.bad_frames,
            l.write_ns as f64 / 1e3,
            l.echo_ns as f64 / 1e3,
            l.echo_seq
        )?;
        if l.robot as usize == self.n {
            self.csv.flush()?;
        }
        Ok(true)
    }

    pub fn close(&mut self) -> Result<(), Error> {
        self.csv.flush()?;
        self.csv.get_ref().sync_all()?;
        Ok(())
    }
}
