//! The frame format against an independent reading of its definition: COBS and the CRC are
//! written out here from their papers' definitions (not the crates'), postcard's varint and
//! zigzag by hand.

use proptest::prelude::*;
use robot_proto::{encode, Command, Decoder, FrameError, Report, MAX_FRAME};

/// CRC-16/IBM-3740 bit by bit (poly 0x1021, init 0xFFFF, no reflection, no xor-out).
fn crc16(data: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in data {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// COBS (Cheshire & Baker 1999): each zero-free run prefixed by its length + 1.
fn cobs(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0];
    let mut code_at = 0;
    for &b in data {
        if b == 0 {
            out[code_at] = (out.len() - code_at) as u8;
            code_at = out.len();
            out.push(0);
        } else {
            out.push(b);
            if out.len() - code_at == 0xFF {
                out[code_at] = 0xFF;
                code_at = out.len();
                out.push(0);
            }
        }
    }
    out[code_at] = (out.len() - code_at) as u8;
    out
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    loop {
        let b = (v & 0x7F) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

fn zigzag(v: i32) -> u64 {
    ((v << 1) ^ (v >> 31)) as u32 as u64
}

fn expected(c: &Command) -> Vec<u8> {
    let mut body = vec![];
    varint(c.seq as u64, &mut body);
    varint(zigzag(c.left_mrad_s), &mut body);
    varint(zigzag(c.right_mrad_s), &mut body);
    varint(c.ttl_ms as u64, &mut body);
    body.extend_from_slice(&crc16(&body).to_le_bytes());
    let mut frame = cobs(&body);
    frame.push(0);
    frame
}

fn frame_of<T: serde::Serialize>(m: &T) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(m, &mut out);
    out[..n].to_vec()
}

fn decode_all<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Vec<Result<T, FrameError>> {
    let mut d = Decoder::<T>::new();
    bytes.iter().filter_map(|&b| d.push(b)).collect()
}

#[test]
fn the_crc_is_ibm_3740() {
    // the catalogue's check value of CRC-16/IBM-3740 over "123456789"
    assert_eq!(crc16(b"123456789"), 0x29B1);
}

#[test]
fn a_command_is_the_bytes_the_definition_gives() {
    let c = Command {
        seq: 300,
        left_mrad_s: -1500,
        right_mrad_s: 2000,
        ttl_ms: 150,
    };
    assert_eq!(frame_of(&c), expected(&c));
    // 2 + 2 + 2 + 2 bytes of varints, 2 of CRC, 1 of COBS, 1 delimiter
    assert_eq!(frame_of(&c).len(), 12);
}

#[test]
fn garbage_before_a_frame_is_dropped_and_the_frame_read() {
    let c = Command {
        seq: 7,
        left_mrad_s: 10,
        right_mrad_s: -10,
        ttl_ms: 100,
    };
    let mut line = vec![0x13, 0x99, 0x00];
    line.extend(vec![0x55; 40]); // longer than any frame, no delimiter
    line.push(0);
    line.extend(frame_of(&c));
    let got = decode_all::<Command>(&line);
    assert!(matches!(got[0], Err(FrameError::Cobs | FrameError::Crc)));
    assert_eq!(got[1], Err(FrameError::TooLong));
    assert_eq!(got[2], Ok(c));
    assert_eq!(got.len(), 3);
}

#[test]
fn a_report_round_trips() {
    let r = Report {
        seq: u32::MAX,
        left_counts: i32::MIN,
        right_counts: i32::MAX,
        flags: 7,
        battery_mv: 4100,
    };
    let f = frame_of(&r);
    assert!(f.len() <= MAX_FRAME);
    assert_eq!(decode_all::<Report>(&f), vec![Ok(r)]);
}

fn command() -> impl Strategy<Value = Command> {
    (any::<u32>(), any::<i32>(), any::<i32>(), any::<u16>()).prop_map(|(seq, l, r, ttl)| Command {
        seq,
        left_mrad_s: l,
        right_mrad_s: r,
        ttl_ms: ttl,
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// Every command is its definition's bytes, fits a frame, and decodes to itself.
    #[test]
    fn any_command_round_trips(c in command()) {
        let f = frame_of(&c);
        prop_assert_eq!(&f, &expected(&c));
        prop_assert!(f.len() <= MAX_FRAME);
        prop_assert_eq!(decode_all::<Command>(&f), vec![Ok(c)]);
    }

    /// A flipped bit never turns a frame into a different command, and the decoder reads
    /// the next frame after it (unless the bit was in the delimiter: then the two frames
    /// run together and both are lost).
    #[test]
    fn a_flipped_bit_is_never_a_command(c in command(), at in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut f = frame_of(&c);
        let i = at.index(f.len());
        let delimiter = i == f.len() - 1;
        f[i] ^= 1 << bit;
        let next = Command { seq: c.seq.wrapping_add(1), ..c };
        f.extend(frame_of(&next));
        let got = decode_all::<Command>(&f);
        if !delimiter {
            prop_assert_eq!(got.last(), Some(&Ok(next)));
        }
        for g in got.iter().filter(|g| **g != Ok(next)) {
            prop_assert!(g.is_err(), "corruption accepted as {:?}", g);
        }
    }
}
