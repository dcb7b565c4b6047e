//! Haptic rendering: what stands between a device and the simulated tissue.
//!
//! - [`coupling`]: the virtual coupling, a simulated rigid tool pulled to the
//!   device's pose by a spring-damper whose gains come from the device's declared
//!   limits (passive by Colgate's bound); the device is sent the coupling's force.
//! - [`local`]: the local linear model of each tool's force, refreshed after each
//!   step, that the haptic thread (`serve --haptic-rate`) answers poses from.
//!
//! Plain maths over `nalgebra`, no I/O: the session ([`crate::session`]) drives it
//! tick by tick from the loop's events, so a recording replays it bit for bit.

pub mod coupling;
pub mod local;
