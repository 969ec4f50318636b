//! The project's robot protocol, as the robot runs it: `no_std`, no allocation, usable as is
//! by firmware on a microcontroller (and by `robot-link`, the host side, and its emulator).
//!
//! A frame on the line is `COBS(postcard(message) ++ CRC-16/IBM-3740 little-endian) 0x00`:
//! postcard keeps the messages small (varints), the CRC catches flipped bytes, and COBS
//! leaves 0x00 only as the delimiter, so a decoder that lost its place resynchronises at
//! the next zero. The host sends [`Command`]s, the robot answers each accepted one with a
//! [`Report`]. [`Firmware`] is the robot's whole rule set: a command is obeyed for its
//! time-to-live and no longer (the watchdog), an older or repeated sequence is ignored.
//! The protocol's text is `docs/robot-protocol.md`.
#![no_std]
#![warn(missing_docs)]

mod firmware;
mod frame;
mod msg;

pub use firmware::{Firmware, Wheels};
pub use frame::{encode, Decoder, FrameError, MAX_FRAME};
pub use msg::{flags, Command, Report, MAX_TTL_MS};
