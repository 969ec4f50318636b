//! The project's protocol, host side.

use super::{mrad_s, Protocol, Reply};
use robot_proto::{encode, Command, Decoder, Report, MAX_FRAME};

/// The project's protocol (`docs/robot-protocol.md`).
#[derive(Default)]
pub struct Fm {
    decoder: Decoder<Report>,
}

impl Protocol for Fm {
    fn request(&mut self, seq: u32, wheels: [f64; 2], ttl_ms: u16, out: &mut Vec<u8>) {
        let c = Command {
            seq,
            left_mrad_s: mrad_s(wheels[0]),
            right_mrad_s: mrad_s(wheels[1]),
            ttl_ms,
        };
        let mut f = [0u8; MAX_FRAME];
        let n = encode(&c, &mut f);
        out.extend_from_slice(&f[..n]);
    }

    fn feed(&mut self, byte: u8) -> Option<Result<Reply, ()>> {
        Some(match self.decoder.push(byte)? {
            Ok(r) => Ok(Reply {
                seq: r.seq,
                counts: [r.left_counts as i64, r.right_counts as i64],
                flags: r.flags,
                battery: r.battery_mv,
            }),
            Err(_) => Err(()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the robot's own decoder (`robot_proto`) reads back the command, speeds in
    /// mrad/s rounded to nearest.
    #[test]
    fn a_request_is_the_robots_command() {
        let mut out = vec![];
        Fm::default().request(9, [1.2345, -0.0004], 150, &mut out);
        let mut d = Decoder::<Command>::new();
        let got: Vec<_> = out.iter().filter_map(|&b| d.push(b)).collect();
        let want = Command {
            seq: 9,
            left_mrad_s: 1235,
            right_mrad_s: 0,
            ttl_ms: 150,
        };
        assert_eq!(got, vec![Ok(want)]);
    }
}
