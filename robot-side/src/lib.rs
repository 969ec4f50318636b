//! The robots' side of the wire, whoever moves the robots: `plant-sim` (simulated robots) and
//! `robot-link` (real robots over serial links, with a live camera) run the same rules.
//!
//! - [`robot`]: one robot's command in force (the agent's last, held until the next; zero
//!   after [`robot::SILENCE_S`] of silence), its liveness, and its record of each sample.
//! - [`side`]: the ports of the robots' side (the agents' commands in, the records out), the
//!   start-up handshake, and the collection of a sample's commands.

pub mod robot;
pub mod side;
