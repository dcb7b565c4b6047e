//! The bench harness behind `palpate bench`: accuracy against run time, the
//! stability map, the speed sweep, the cost of recording and haptic rendering
//! (direct against virtual coupling with a simulated hand and device), the
//! pose-to-wrench latency over DDS with the server's stages, and the soak (the
//! server for minutes or hours under DDS peers, its memory and misses sampled). Each writes CSV and plots (SVG and PNG) into
//! an output folder; `--quick` runs one small point of each (for CI: it checks the
//! harness works and asserts nothing about time).
//!
//! This is an application layer (it loads scenes, times runs and draws), kept out of
//! the physics; it uses `anyhow` for its errors like the binary does.

pub mod accuracy;
pub mod fem;
pub mod haptic;
pub mod latency;
pub mod model_error;
pub mod plot;
pub mod press;
pub mod record;
pub mod soak;
pub mod speed;
pub mod stability;
pub mod table;

/// The DDS domain of the benches that serve over loopback (`latency`, `soak`): the
/// environment's `ROS_DOMAIN_ID` plus 100, at most 232, so that they keep off a
/// user's own domain.
pub fn domain() -> u16 {
    let base: u16 = std::env::var("ROS_DOMAIN_ID")
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(0);
    (base + 100).min(232)
}
