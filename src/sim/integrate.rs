//! Stage 2 (symplectic Euler) and stage 5 (the velocity update and the
//! containment of non-finite nodes).

use crate::mesh::Vec3;

/// `v += h F / m`, `x += h v` on the free nodes (`inv_mass > 0`), keeping the
/// positions before the update in `x_before` (all nodes).
pub fn symplectic_euler(
    h: f64,
    inv_mass: &[f64],
    force: &[Vec3],
    x: &mut [Vec3],
    v: &mut [Vec3],
    x_before: &mut [Vec3],
) {
    for i in 0..x.len() {
        x_before[i] = x[i];
        let w = inv_mass[i];
        if w > 0.0 {
            v[i] += force[i] * (h * w);
            x[i] += v[i] * h;
        }
    }
}

/// `v = (x - x_before) / h` on the free nodes, then [`quarantine`] in the same
/// pass (each node's own check, as a pass of its own would make it). Returns how
/// many nodes the latter touched.
pub fn velocity_update(
    h: f64,
    inv_mass: &[f64],
    x: &mut [Vec3],
    x_before: &[Vec3],
    v: &mut [Vec3],
) -> u32 {
    let mut n = 0;
    for i in 0..x.len() {
        if inv_mass[i] > 0.0 {
            v[i] = (x[i] - x_before[i]) / h;
        }
        n += contain(&mut x[i], &mut v[i], &x_before[i]);
    }
    n
}

/// Contains non-finite state: every node whose position or velocity is NaN or
/// infinite goes back to `x_before`, at rest. Returns how many nodes it touched
/// (0 in a healthy run).
pub fn quarantine(x: &mut [Vec3], v: &mut [Vec3], x_before: &[Vec3]) -> u32 {
    let mut n = 0;
    for i in 0..x.len() {
        n += contain(&mut x[i], &mut v[i], &x_before[i]);
    }
    n
}

/// [`quarantine`] of one node: 1 if it went back, else 0.
#[inline(always)]
fn contain(x: &mut Vec3, v: &mut Vec3, x_before: &Vec3) -> u32 {
    let ok = x.iter().all(|c| c.is_finite()) && v.iter().all(|c| c.is_finite());
    if !ok {
        *x = *x_before;
        *v = Vec3::zeros();
    }
    u32::from(!ok)
}
