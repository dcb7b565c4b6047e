//! The ROS 2 node of Palpate (`palpate serve`): tool poses in and wrenches out
//! over DDS (`ros2-client` on RustDDS) around a fixed-rate physics loop running on
//! its own OS thread, with the ROS 2 parameter services.
//!
//! The messages it sends are the plain structs of [`crate::msgs`], shared with the
//! recordings and the live view; only this module (and `replay`'s republisher,
//! through [`node::open_node`]) talks DDS. `stats` holds the loop's fixed-size
//! timing statistics; `security` finds the DDS Security enclave (SROS2 keystores);
//! `wire` decodes the samples the node subscribes to, as its readers do (for the
//! fuzz target and tests); `params` the node's parameters.

/// `eprintln!` that never stops the server: the line goes through
/// [`crate::console`] (queued for its own thread, so a full pipe does not block),
/// and a closed or broken stderr is ignored, where `eprintln!` panics.
macro_rules! status {
    ($($t:tt)*) => {{
        $crate::console::line(&format!($($t)*));
    }};
}

pub mod node;
pub mod params;
pub mod security;
mod serve_loop;
pub mod stats;
pub mod wire;
