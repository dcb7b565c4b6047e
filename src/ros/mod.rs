//! The ROS 2 side of Palpate (`palpate serve`): messages mirroring their `.msg`
//! definitions, and the node that streams tool poses in and wrenches out around a
//! fixed-rate physics loop running on its own OS thread.

pub mod msgs;
pub mod node;
