//! The link from the agents' commands to real robots, as a library: how robots are described
//! (`config`), how a command is carried (`protocol`, `port`), and the robots' far end
//! (`emulator`, `pty`). Which command is in force for each robot is the `robot-side` crate's,
//! shared with `plant-sim`. The `robot-link` binary runs it against real ports; `plant-sim`
//! hosts emulated robots with it.

pub mod config;
pub mod emulator;
pub mod port;
pub mod protocol;
pub mod pty;
