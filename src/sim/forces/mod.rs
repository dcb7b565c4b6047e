//! The force terms (MODEL.md section 2), one file each:
//!
//! - [`external`]: gravity, drag and loads; it sets the force buffer.
//! - [`springs`]: the `springs` material's nonlinear springs (and the damping, in the
//!   same pass, when both are on).
//! - [`damping`]: the seed's spring damping, alone (with a FEM material).
//! - [`volume`]: the virtual body springs on the tetrahedra.
//! - [`fem`]: a per-tetrahedron finite-element material ([`crate::sim::fem`]).
//!
//! Each internal term is a sum over springs or tetrahedra with an `apply` over a range
//! of them; the step's plan ([`super::plan`]) lists the terms that are on, in a fixed
//! order, and runs the list on each of two fixed halves of the springs and
//! tetrahedra, into two buffers that it then adds. A term that is off is not in the
//! plan. A term with per-element data prepares it once (the FEM term's `Dm^-1`).
//!
//! A new term is a file here with its struct and `apply`, and a variant of
//! [`Term`].

pub mod damping;
pub mod external;
pub mod fem;
pub mod springs;
pub mod volume;

pub use damping::{Damping, DampingTerm, ZeroLaw};
pub use external::{External, Load};
pub use fem::FemTerm;
pub use springs::{
    spring_pass, spring_range, CubicLinearLaw, Law, LinearLaw, SeedLiteralLaw, SpringLaw,
    SpringTerm,
};
pub use volume::{
    volume_centroid_pass, volume_gradient, volume_gradient_pass, volume_gradient_range, VolumeForm,
    VolumeSpring, VolumeTerm,
};

use super::plan::Stage;
use crate::mesh::Vec3;
use crate::model::Model;
use nalgebra::Matrix3;

/// What the internal terms read: the model, the state and the substep.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// The model (springs, tetrahedra, masses).
    pub model: &'a Model,
    /// Positions.
    pub x: &'a [Vec3],
    /// Velocities.
    pub v: &'a [Vec3],
    /// The substep (s).
    pub h: f64,
}

/// The per-tet data of one half of the tetrahedra, sliced to it: what the FEM term
/// reads (`Dm^-1`, `V0`) and carries (the rotations). Empty without a FEM material.
#[derive(Debug)]
pub struct TetState<'a> {
    /// `Dm^-1` per tet.
    pub dm_inv: &'a [Matrix3<f64>],
    /// Rest volume per tet.
    pub volume: &'a [f64],
    /// Warm start of each tet's polar decomposition (updated).
    pub rotation: &'a mut [[f64; 4]],
    /// Each tet's rotation matrix at the last implicit evaluation.
    pub r: &'a mut [Matrix3<f64>],
    /// The half's tets in the lane kernel's order
    /// ([`crate::sim::fem::FemTets::lane_tets`]).
    pub lane_tets: &'a [[u32; 4]],
    /// `Dm^-1`, `V0 mu'` and `V0 lambda'` lane by lane, in blocks of
    /// [`TetState::lane_tets`] from the half's first.
    pub blocks: &'a [crate::sim::fem::TetBlock],
    /// The tet edges' damping coefficients in the same blocks (empty when the
    /// damping is not fused into the FEM term).
    pub edges: &'a [crate::sim::fem::EdgeBlock],
    /// The material classes ([`crate::sim::fem::FemTets::materials`]).
    pub materials: &'a [crate::sim::fem::TetMaterial],
    /// Each tet's class.
    pub class: &'a [u32],
    /// The nodes' displacements and velocities in `f32`, filled for the step's
    /// evaluation ([`crate::sim::fem::FemTets::nodes`]; all the nodes, not a half).
    pub nodes: &'a [crate::sim::lanes::NodeRow],
    /// The lane kernel's per-node sums, one per node (this half's own; overwritten
    /// by each evaluation).
    pub acc: &'a mut [crate::sim::lanes::NodeForce],
}

impl TetState<'_> {
    /// No per-tet data (no FEM material).
    pub fn empty() -> Self {
        TetState {
            dm_inv: &[],
            volume: &[],
            rotation: &mut [],
            r: &mut [],
            lane_tets: &[],
            blocks: &[],
            edges: &[],
            materials: &[],
            class: &[],
            nodes: &[],
            acc: &mut [],
        }
    }
}

/// An internal force term of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Term {
    /// Springs (the `springs` material), with damping fused when it is on.
    Springs(SpringTerm),
    /// Spring damping alone.
    Damping(DampingTerm),
    /// Gradient-form volume springs.
    Volume(VolumeTerm),
    /// A FEM material.
    Fem(FemTerm),
}

impl Term {
    /// The stage its time is counted under.
    pub fn stage(&self) -> Stage {
        match self {
            Term::Springs(_) => Stage::Springs,
            Term::Damping(_) => Stage::Damping,
            Term::Volume(_) => Stage::Volume,
            Term::Fem(_) => Stage::Fem,
        }
    }

    /// Adds its forces over the springs of `springs` and the tetrahedra of `tets`
    /// (`st` sliced to them) into `f`.
    #[inline]
    pub fn apply(
        &self,
        inp: &Inputs,
        springs: std::ops::Range<usize>,
        tets: std::ops::Range<usize>,
        st: &mut TetState,
        f: &mut [Vec3],
    ) {
        match self {
            Term::Springs(t) => t.apply(inp, springs, f),
            Term::Damping(t) => t.apply(inp, springs, f),
            Term::Volume(t) => t.apply(inp, tets, f),
            Term::Fem(t) => t.apply(inp, tets, st, f),
        }
    }
}
