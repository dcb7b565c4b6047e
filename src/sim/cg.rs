//! Jacobi-preconditioned conjugate gradients on per-node 3-vectors, matrix-free: the
//! linear solver of the implicit step ([`super::implicit`]) and of the bench's
//! static FEM reference.
//!
//! Solves `A x = b` from `x = 0` for a symmetric positive (semi-)definite `A` given
//! as its product, with the preconditioner `z = w r` (componentwise weights, 0 on
//! held degrees of freedom). Stops when `|r| <= tolerance |b|`, after `max_iter`
//! rounds, or when `p . A p` is not positive and finite (a breakdown, reported by
//! the residual). Every sum runs in node order, so the result is deterministic.

use crate::mesh::Vec3;

/// Work buffers, kept between solves so that a solve allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    r: Vec<Vec3>,
    z: Vec<Vec3>,
    p: Vec<Vec3>,
    ap: Vec<Vec3>,
}

/// How a solve ended.
#[derive(Debug, Clone, Copy)]
pub struct Outcome {
    /// Rounds taken.
    pub iterations: u32,
    /// `|r| / |b|` at the end (0 when `b = 0`).
    pub residual: f64,
}

fn dot(a: &[Vec3], b: &[Vec3]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.dot(y)).sum()
}

/// Solves `A x = b` into `x` (overwritten), `apply(p, ap)` writing `ap = A p`, `w`
/// the Jacobi weights.
pub fn solve(
    mut apply: impl FnMut(&[Vec3], &mut [Vec3]),
    w: &[Vec3],
    b: &[Vec3],
    x: &mut [Vec3],
    tolerance: f64,
    max_iter: u32,
    s: &mut Scratch,
) -> Outcome {
    let n = b.len();
    for v in [&mut s.r, &mut s.z, &mut s.p, &mut s.ap] {
        v.resize(n, Vec3::zeros());
    }
    let precondition = |r: &[Vec3], z: &mut [Vec3]| {
        for ((z, r), w) in z.iter_mut().zip(r).zip(w) {
            *z = r.component_mul(w);
        }
    };
    x.iter_mut().for_each(|v| *v = Vec3::zeros());
    s.r.copy_from_slice(b);
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 || !bnorm.is_finite() {
        return Outcome {
            iterations: 0,
            residual: if bnorm == 0.0 { 0.0 } else { f64::NAN },
        };
    }
    precondition(&s.r, &mut s.z);
    s.p.copy_from_slice(&s.z);
    let mut rz = dot(&s.r, &s.z);
    let mut residual = 1.0;
    let mut iterations = 0;
    while iterations < max_iter && residual > tolerance {
        apply(&s.p, &mut s.ap);
        let pap = dot(&s.p, &s.ap);
        if pap <= 0.0 || !pap.is_finite() {
            break;
        }
        let alpha = rz / pap;
        for (((x, r), p), ap) in x.iter_mut().zip(&mut s.r).zip(&s.p).zip(&s.ap) {
            *x += p * alpha;
            *r -= ap * alpha;
        }
        iterations += 1;
        residual = dot(&s.r, &s.r).sqrt() / bnorm;
        if residual <= tolerance {
            break;
        }
        precondition(&s.r, &mut s.z);
        let rz2 = dot(&s.r, &s.z);
        let beta = rz2 / rz;
        rz = rz2;
        for (p, z) in s.p.iter_mut().zip(&s.z) {
            *p = z + *p * beta;
        }
    }
    Outcome {
        iterations,
        residual,
    }
}
