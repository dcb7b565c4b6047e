//! Jacobi-preconditioned conjugate gradients on per-node 3-vectors, matrix-free: the
//! linear solver of the implicit step ([`super::implicit`]) and of the bench's
//! static FEM reference.
//!
//! Solves `A x = b` from `x = 0` for a symmetric positive (semi-)definite `A` given
//! as its product, with the preconditioner `z = w r` (componentwise weights, 0 on
//! held degrees of freedom). Stops when `|r| <= tolerance |b|`, after `max_iter`
//! rounds, or when `p . A p` is not positive and finite (a breakdown, reported by
//! the residual). Every sum runs in node order, so the result is deterministic.
//!
//! ## Nodes held along a normal ([`solve_constrained`])
//! Frictionless contact in a linear(ised) solve: node `i` of a constraint must move
//! by `depth_i` along the unit normal `n_i` (onto the tool's surface) and is free
//! in the tangent plane. With `P` the per-node projector `I - n_i n_i^T` (identity
//! elsewhere) and `d_c = depth_i n_i` on the held nodes, the update is
//! `d = d_c + y` with `P A P y = P (b - A d_c)`: CG on the tangent space, the
//! products and the preconditioned residual projected by `P` (so every search
//! direction stays in it). The contact force on node `i` is the normal part of the
//! residual the constraint absorbs, `lambda_i = n_i . (A d - b)_i`: positive when the
//! tool pushes the node out, negative when it would have to pull (the caller
//! releases such a node).
//!
//! A point inside a triangle (`p = sum_k w_k x_k`, a tool between nodes) cannot be
//! held this way, since its constraint couples three nodes; it is [`Pushed`]
//! instead, by a stiff normal spring: `J = (w_k n^T)_k`, the system gains
//! `kappa J^T J` and the right-hand side `(kappa depth + lambda0) J^T`, and its
//! force is `lambda = lambda0 + kappa (depth - J d)`. With `lambda0` the last round's
//! force this is the augmented Lagrangian method: repeated, the point's remaining
//! penetration falls by `1 / (1 + kappa s)` a round (`s` its compliance).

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
    apply: impl FnMut(&[Vec3], &mut [Vec3]),
    w: &[Vec3],
    b: &[Vec3],
    x: &mut [Vec3],
    tolerance: f64,
    max_iter: u32,
    s: &mut Scratch,
) -> Outcome {
    pcg(apply, |r, z| jacobi(w, r, z), b, x, tolerance, max_iter, s)
}

/// The Jacobi preconditioner `z = w r`, componentwise.
fn jacobi(w: &[Vec3], r: &[Vec3], z: &mut [Vec3]) {
    for ((z, r), w) in z.iter_mut().zip(r).zip(w) {
        *z = r.component_mul(w);
    }
}

/// A node held along a normal: it moves by `depth` along the unit `normal`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// Node index.
    pub node: u32,
    /// Unit normal (out of the tool).
    pub normal: Vec3,
    /// Prescribed displacement along `normal` (m).
    pub depth: f64,
}

/// A point of a triangle pushed along a normal by a stiff spring (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pushed {
    /// The triangle's corners.
    pub nodes: [u32; 3],
    /// The point's barycentric weights.
    pub weights: [f64; 3],
    /// Unit normal (out of the tool).
    pub normal: Vec3,
    /// Its penetration along `normal` (m).
    pub depth: f64,
    /// Spring stiffness `kappa` (N/m).
    pub stiffness: f64,
    /// Force it already carries, `lambda0` (N).
    pub preload: f64,
}

impl Pushed {
    /// `J p = sum_k w_k n . p_k`.
    fn j(&self, p: &[Vec3]) -> f64 {
        (0..3)
            .map(|k| self.weights[k] * self.normal.dot(&p[self.nodes[k] as usize]))
            .sum()
    }

    /// `y += c J^T`.
    fn add_jt(&self, c: f64, y: &mut [Vec3]) {
        for k in 0..3 {
            y[self.nodes[k] as usize] += self.normal * (c * self.weights[k]);
        }
    }
}

/// Work buffers of [`solve_constrained`] (beside a [`Scratch`]).
#[derive(Debug, Clone, Default)]
pub struct HeldScratch {
    /// Per node: its held normal, or zero.
    normal: Vec<Vec3>,
    rhs: Vec<Vec3>,
    ad: Vec<Vec3>,
    w: Vec<Vec3>,
    bp: Vec<Vec3>,
}

/// Solves `A d = b` into `d` with the nodes of `held` moved by their depth along
/// their normal and free in the tangent plane, and the triangle points of `pushed`
/// pushed by their springs (module docs); writes each held node's normal contact
/// force (N, positive pushing out) into `lambda`, and each pushed point's into
/// `lambda_pushed`.
#[allow(clippy::too_many_arguments)]
pub fn solve_constrained(
    mut apply: impl FnMut(&[Vec3], &mut [Vec3]),
    w: &[Vec3],
    b: &[Vec3],
    (held, pushed): (&[Held], &[Pushed]),
    d: &mut [Vec3],
    (lambda, lambda_pushed): (&mut Vec<f64>, &mut Vec<f64>),
    tolerance: f64,
    max_iter: u32,
    s: &mut Scratch,
    hs: &mut HeldScratch,
) -> Outcome {
    let n = b.len();
    let HeldScratch {
        normal,
        rhs,
        ad,
        w: wp,
        bp,
    } = hs;
    normal.clear();
    normal.resize(n, Vec3::zeros());
    rhs.resize(n, Vec3::zeros());
    ad.resize(n, Vec3::zeros());
    // The springs' share of the Jacobi weights: 1 / (1 / w + kappa w_k^2 n^2).
    wp.clear();
    wp.extend_from_slice(w);
    for r in pushed {
        for k in 0..3 {
            let i = r.nodes[k] as usize;
            let add = r.normal.component_mul(&r.normal) * (r.stiffness * r.weights[k].powi(2));
            for c in 0..3 {
                if wp[i][c] > 0.0 {
                    wp[i][c] = 1.0 / (1.0 / wp[i][c] + add[c]);
                }
            }
        }
    }
    // A' = A + sum kappa J^T J
    let mut apply = |p: &[Vec3], ap: &mut [Vec3]| {
        apply(p, ap);
        for r in pushed {
            r.add_jt(r.stiffness * r.j(p), ap);
        }
    };
    // b' = b + sum (kappa depth + lambda0) J^T
    bp.clear();
    bp.extend_from_slice(b);
    for r in pushed {
        r.add_jt(r.stiffness * r.depth + r.preload, bp);
    }
    // d_c: the held nodes' prescribed motion.
    d.iter_mut().for_each(|v| *v = Vec3::zeros());
    for h in held {
        normal[h.node as usize] = h.normal;
        d[h.node as usize] = h.normal * h.depth;
    }
    let project = |normal: &[Vec3], v: &mut [Vec3]| {
        for h in held {
            let i = h.node as usize;
            v[i] -= normal[i] * normal[i].dot(&v[i]);
        }
    };
    // rhs = P (b' - A' d_c)
    apply(d, ad);
    for ((r, b), ad) in rhs.iter_mut().zip(bp.iter()).zip(ad.iter()) {
        *r = b - ad;
    }
    project(normal, rhs);
    let normal = &*normal;
    let wp = &*wp;
    let out = pcg(
        |p, ap| {
            apply(p, ap);
            project(normal, ap);
        },
        |r, z| {
            jacobi(wp, r, z);
            project(normal, z);
        },
        rhs,
        d,
        tolerance,
        max_iter,
        s,
    );
    // d = d_c + y
    for h in held {
        d[h.node as usize] += h.normal * h.depth;
    }
    apply(d, ad);
    lambda.clear();
    lambda.extend(held.iter().map(|h| {
        let i = h.node as usize;
        h.normal.dot(&(ad[i] - bp[i]))
    }));
    lambda_pushed.clear();
    lambda_pushed.extend(
        pushed
            .iter()
            .map(|r| r.preload + r.stiffness * (r.depth - r.j(d))),
    );
    out
}

/// Preconditioned CG with the preconditioner `precondition(r, z)` writing `z`.
fn pcg(
    mut apply: impl FnMut(&[Vec3], &mut [Vec3]),
    precondition: impl Fn(&[Vec3], &mut [Vec3]),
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
