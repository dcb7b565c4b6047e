//! # Palpate
//!
//! A real-time soft-tissue simulation engine: the position-constrained nonlinear
//! mass-spring method (see `MODEL.md` restated in [`sim`]) on tetrahedral meshes, with
//! rigid tools in contact, for haptic teleoperation and virtual surgery.
//!
//! ## Layout
//!
//! Data flows one way; a lower layer never imports a higher one:
//!
//! ```text
//! mesh   -> read / generate / validate tetrahedral meshes (the only mesh file I/O)
//! model  -> TetMesh + material -> Model (topology, rest state, masses) + State
//! contact-> tool shapes and poses (parry) against the surface
//! sim    -> the step: forces, integration, constraints, contact response (no I/O)
//! scene  -> YAML scene files -> a ready Simulation (units converted to SI)
//! haptic -> virtual coupling: the simulated tool, gains from the device limits
//! msgs   -> ROS 2 message structs, their .msg schemas and CDR bytes (plain data)
//! session-> one tick of a session: the loop's decisions as events, outputs as messages
//! record -> MCAP recordings: writer thread, reading, recover, info
//! live   -> the live view for Foxglove: a WebSocket server (the Foxglove SDK), no DDS
//! ros    -> the ROS 2 node around the loop (DDS), its parameter services
//! replay -> a recording run again (verify bit for bit), republished, or a rosbag2 log
//! app    -> the command-line jobs (simulate) used by `main`; bench -> the harness
//! console-> stderr (the log, status lines) written off-thread: a full pipe never blocks
//! ```
//!
//! The physics (`mesh`, `model`, `contact`, `sim`) has no middleware dependency, so
//! it can be tested, benchmarked and replayed on its own; `session`, `record` and
//! `live` use only the plain message structs of `msgs`, never DDS, and only `ros`
//! (with `replay`'s republisher and the latency bench, which run a node) does.

#![warn(missing_docs)]

pub mod app;
pub mod bench;
pub mod console;
pub mod contact;
pub mod haptic;
pub mod live;
pub mod mesh;
pub mod model;
pub mod msgs;
pub mod record;
pub mod replay;
pub mod ros;
pub mod scene;
pub mod session;
pub mod sim;
