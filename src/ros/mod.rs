//! The ROS 2 side of Palpate (`palpate serve`): messages mirroring their `.msg`
//! definitions, their schemas and CDR bytes (shared with the recordings), and the node
//! that streams tool poses in and wrenches out around a fixed-rate physics loop
//! running on its own OS thread.
//!
//! `msgs` and `schema` are plain data (serde); only `node` and `publish` talk DDS;
//! `stats` holds the loop's fixed-size timing statistics.
//! `wire` decodes the samples the node subscribes to, as its readers do (for the
//! fuzz target and tests).

pub mod msgs;
pub mod node;
pub mod params;
pub mod schema;
pub mod stats;
pub mod wire;
