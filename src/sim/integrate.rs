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

/// `v = (x - x_before) / h` on the free nodes.
pub fn velocity_update(h: f64, inv_mass: &[f64], x: &[Vec3], x_before: &[Vec3], v: &mut [Vec3]) {
    for i in 0..x.len() {
        if inv_mass[i] > 0.0 {
            v[i] = (x[i] - x_before[i]) / h;
        }
    }
}

/// Contains non-finite state: every node whose position or velocity is NaN or
/// infinite goes back to `x_before`, at rest. Returns how many nodes it touched
/// (0 in a healthy run).
pub fn quarantine(x: &mut [Vec3], v: &mut [Vec3], x_before: &[Vec3]) -> u32 {
    let mut n = 0;
    for i in 0..x.len() {
        let ok = x[i].iter().all(|c| c.is_finite()) && v[i].iter().all(|c| c.is_finite());
        if !ok {
            x[i] = x_before[i];
            v[i] = Vec3::zeros();
            n += 1;
        }
    }
    n
}
