//! The link from the agents' commands to the robots, as a library: which command is in
//! force for each robot (`side`, `robot`), how robots are described (`config`), how a
//! command is carried (`protocol`, `port`), and the robots' far end (`emulator`, `pty`).
//! The `robot-link` binary runs it against real ports; `plant-sim` hosts emulated robots
//! with it.

pub mod config;
pub mod emulator;
pub mod port;
pub mod protocol;
pub mod pty;
pub mod robot;
pub mod side;
