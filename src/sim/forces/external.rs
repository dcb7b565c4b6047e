//! The external term: gravity `m g`, the optional mass-proportional drag
//! `-drag m v`, and the scene's loads (constant forces on node sets, ramped in and
//! limited in time). It sets the force buffer (the first term of every plan); the
//! internal terms add to it.

use crate::mesh::Vec3;

/// A constant force on a set of nodes, optionally ramped in and limited in time.
#[derive(Debug, Clone, PartialEq)]
pub struct Load {
    /// Nodes it acts on.
    pub nodes: Vec<u32>,
    /// Force on each node (N).
    pub force: Vec3,
    /// Time (s) over which it ramps linearly from 0 to full.
    pub ramp: f64,
    /// Time (s) after which it stops (infinity: never).
    pub until: f64,
}

/// The external term of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct External {
    /// Gravity (m/s^2).
    pub gravity: Vec3,
    /// Drag coefficient (1/s); none when off.
    pub drag: Option<f64>,
}

impl External {
    /// Sets `f` to the external forces at time `t`: gravity and drag on every node
    /// (of mass `mass` and velocity `v`), then each load still acting.
    pub fn apply(&self, loads: &[Load], t: f64, mass: &[f64], v: &[Vec3], f: &mut [Vec3]) {
        let g = self.gravity;
        match self.drag {
            None => {
                for (fi, mi) in f.iter_mut().zip(mass) {
                    *fi = g * *mi;
                }
            }
            Some(c) => {
                for ((fi, mi), vi) in f.iter_mut().zip(mass).zip(v) {
                    *fi = (g - vi * c) * *mi;
                }
            }
        }
        for l in loads {
            if t >= l.until {
                continue;
            }
            let s = if l.ramp > 0.0 {
                (t / l.ramp).min(1.0)
            } else {
                1.0
            };
            for &i in &l.nodes {
                f[i as usize] += l.force * s;
            }
        }
    }
}

/// Whether a load is still ramping in or about to stop at time `t` (a body under
/// such a load must not fall asleep).
pub fn loads_changing(loads: &[Load], t: f64, dt: f64) -> bool {
    loads
        .iter()
        .any(|l| t < l.ramp || (l.until.is_finite() && t < l.until + dt))
}
