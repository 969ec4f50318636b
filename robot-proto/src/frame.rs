//! Framing: `COBS(postcard(message) ++ crc16_le) 0x00`, and a streaming decoder that
//! resynchronises at the next delimiter.

use crc::{Crc, CRC_16_IBM_3740};
use serde::{de::DeserializeOwned, Serialize};

/// The CRC of a frame: CRC-16/IBM-3740 (a.k.a. CCITT-FALSE: poly 0x1021, init 0xFFFF).
const CRC: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// The longest frame on the line, delimiter included (either message is at most 18 bytes
/// of postcard, 2 of CRC, 1 of COBS overhead, 1 delimiter; the rest is margin).
pub const MAX_FRAME: usize = 32;

/// Why bytes on the line were not a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// longer than [`MAX_FRAME`] before a delimiter: discarded up to the next one
    TooLong,
    /// not valid COBS, or shorter than a CRC
    Cobs,
    /// the CRC does not match: a corrupted frame
    Crc,
    /// the CRC matches but the bytes are not the message
    Decode,
}

/// Writes `msg` as one frame (delimiter included) into `out`; returns its length.
pub fn encode<T: Serialize>(msg: &T, out: &mut [u8; MAX_FRAME]) -> usize {
    let mut raw = [0u8; MAX_FRAME];
    let body = postcard::to_slice(msg, &mut raw[..MAX_FRAME - 8])
        .expect("a message fits a frame")
        .len();
    let crc = CRC.checksum(&raw[..body]);
    raw[body..body + 2].copy_from_slice(&crc.to_le_bytes());
    let n = cobs::encode(&raw[..body + 2], &mut out[..MAX_FRAME - 1]);
    out[n] = 0;
    n + 1
}

/// Bytes in, messages out. Holds at most one partial frame; never allocates.
pub struct Decoder<T> {
    buf: [u8; MAX_FRAME],
    len: usize,
    /// dropping bytes until the next delimiter (the frame grew too long)
    skipping: bool,
    _msg: core::marker::PhantomData<T>,
}

impl<T: DeserializeOwned> Default for Decoder<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: DeserializeOwned> Decoder<T> {
    /// An empty decoder, waiting for a frame's first byte (`const`: a robot holds it in a
    /// static).
    pub const fn new() -> Self {
        Decoder {
            buf: [0; MAX_FRAME],
            len: 0,
            skipping: false,
            _msg: core::marker::PhantomData,
        }
    }

    /// One byte from the line: `Some` at a delimiter that ends a frame (a message, or why
    /// it was dropped); `None` otherwise. Empty frames (two delimiters) are ignored.
    pub fn push(&mut self, byte: u8) -> Option<Result<T, FrameError>> {
        if byte != 0 {
            if self.len == MAX_FRAME - 1 {
                self.skipping = true;
            } else if !self.skipping {
                self.buf[self.len] = byte;
                self.len += 1;
            }
            return None;
        }
        let (len, skipped) = (self.len, self.skipping);
        self.len = 0;
        self.skipping = false;
        if skipped {
            return Some(Err(FrameError::TooLong));
        }
        (len > 0).then(|| self.message(len))
    }

    fn message(&mut self, len: usize) -> Result<T, FrameError> {
        let mut raw = [0u8; MAX_FRAME];
        let n = cobs::decode(&self.buf[..len], &mut raw).map_err(|_| FrameError::Cobs)?;
        if n < 3 {
            return Err(FrameError::Cobs);
        }
        let (body, crc) = raw[..n].split_at(n - 2);
        if CRC.checksum(body).to_le_bytes() != crc {
            return Err(FrameError::Crc);
        }
        postcard::from_bytes(body).map_err(|_| FrameError::Decode)
    }
}
