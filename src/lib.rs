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
//! app    -> the command-line jobs (simulate, mesh info/convert) used by `main`
//! ```
//!
//! The physics (`mesh`, `model`, `contact`, `sim`) has no middleware dependency, so
//! it can be tested, benchmarked and replayed on its own.

#![warn(missing_docs)]

pub mod app;
pub mod bench;
pub mod contact;
pub mod mesh;
pub mod model;
pub mod record;
pub mod replay;
pub mod ros;
pub mod scene;
pub mod session;
pub mod sim;
