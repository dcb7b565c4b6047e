//! The finite-element term: the elastic forces of a per-tetrahedron material
//! ([`crate::sim::fem`]: corotated linear elasticity or stable Neo-Hookean), minus
//! the gradient of `sum V0 Psi(F)`. It needs per-tet data, prepared once
//! ([`FemTets::prepare`]: `Dm^-1`, `V0`) and carried between evaluations (the warm
//! start of each tet's rotation), which the step keeps and hands each half.

use super::{Inputs, TetState};
use crate::mesh::Vec3;
use crate::sim::fem::{self, Coefficients, FemMaterial, FemModel, FemTets};

/// The FEM term of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FemTerm {
    /// The energy.
    pub model: FemModel,
    /// Its constants, from `E` and `nu`.
    pub c: Coefficients,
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
            c: material.coefficients(),
            damping: None,
        }
    }

    /// The per-tet data the term needs, from the model's rest shape.
    pub fn prepare(model: &crate::model::Model) -> FemTets {
        FemTets::prepare(model)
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
        let tets = &inp.model.tets.nodes[range];
        if self.model == FemModel::NeoHookean {
            if self.damping.is_some() {
                let (x, v) = (inp.x, inp.v);
                fem::neo_hookean::force_blocks_damped(&self.c, tets, st.blocks, st.edges, x, v, f);
            } else {
                fem::neo_hookean::force_blocks(&self.c, tets, st.blocks, inp.x, f);
            }
        } else {
            let d = (st.dm_inv, st.volume);
            fem::force_range::<false>(self.model, &self.c, tets, d, st.rotation, st.r, inp.x, f);
        }
    }
}
