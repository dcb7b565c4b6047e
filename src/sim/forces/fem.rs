//! The finite-element term: the elastic forces of a per-tetrahedron material
//! ([`crate::sim::fem`]: corotated linear elasticity or stable Neo-Hookean), minus
//! the gradient of `sum V0 Psi(F)`. It needs per-tet data, prepared once
//! ([`FemTets::prepare`]: `Dm^-1`, `V0`) and carried between evaluations (the warm
//! start of each tet's rotation), which the step keeps and hands each half.

use super::{Inputs, TetState};
use crate::mesh::Vec3;
use crate::sim::fem::{self, FemMaterial, FemModel, FemTets};

/// The FEM term of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FemTerm {
    /// The energy (its constants, per tet, are in [`FemTets::materials`]).
    pub model: FemModel,
    /// The seed's linear damping `b0` (N s/m), when it runs in this term's pass
    /// rather than as a [`super::DampingTerm`] of its own: stable Neo-Hookean with
    /// symplectic Euler, damping linear in the speed, and springs that are exactly
    /// the tets' edges ([`crate::sim::plan::Plan::new`]). The per-tet-edge shares of
    /// each spring's coefficient are in [`FemTets::edge_damping`].
    pub damping: Option<f64>,
}

impl FemTerm {
    /// The term of `material`.
    pub fn new(material: &FemMaterial) -> FemTerm {
        FemTerm {
            model: material.model,
            damping: None,
        }
    }

    /// The per-tet data the term needs, from the model's rest shape and `material`.
    pub fn prepare(model: &crate::model::Model, material: &FemMaterial) -> FemTets {
        FemTets::prepare(model, material)
    }

    /// Whether its forces come from the lane kernel, which reads the node rows
    /// ([`crate::sim::fem::FemTets::nodes`]) the step fills for it.
    pub fn uses_node_rows(&self) -> bool {
        self.model == FemModel::NeoHookean
    }

    /// Adds the elastic forces of the tetrahedra of `range` into `f`; `st` holds
    /// those tets' data (sliced to `range`) and their rotations (updated).
    #[inline]
    pub fn apply(
        &self,
        inp: &Inputs,
        range: std::ops::Range<usize>,
        st: &mut TetState,
        f: &mut [Vec3],
    ) {
        if self.uses_node_rows() {
            // `st.nodes` holds `inp.x` and `inp.v` in `f32` (filled by the step);
            // the kernel takes the half's tets in its own order (`st.lane_tets`).
            let tets = st.lane_tets;
            debug_assert_eq!(tets.len(), range.len());
            if self.damping.is_some() {
                let e = st.edges;
                fem::neo_hookean::force_blocks_damped(tets, st.blocks, e, st.nodes, st.acc, f);
            } else {
                fem::neo_hookean::force_blocks(tets, st.blocks, st.nodes, st.acc, f);
            }
        } else {
            let tets = &inp.model.tets.nodes[range];
            let d = (st.dm_inv, st.volume);
            let mats = (st.materials, st.class);
            fem::force_range::<false>(self.model, mats, tets, d, st.rotation, st.r, inp.x, f);
        }
    }
}
