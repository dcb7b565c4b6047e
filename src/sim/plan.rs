//! The step as a plan of passes: which force terms and constraints a substep runs,
//! in which order, built once from the parameters and the model (and again only
//! when the parameters change).
//!
//! ## The stages of one substep, in order
//! A step advances `dt`, split into `substeps` substeps of `h = dt / substeps`. Each
//! substep runs the plan's stages ([`Stage`] names each for the timings):
//!
//! 1. **Forces**: the [`external`](super::forces::external) term sets
//!    `F = m g - drag m v + loads`; then the plan's internal [`Term`]s, in the order
//!    springs (or damping alone), volume, FEM (which takes the linear damping into
//!    its lane kernel under stable Neo-Hookean and symplectic Euler, so that the
//!    plan then has no damping term: [`Plan::new`]), each over the first half of the
//!    springs and tetrahedra into `F` and over the second half into a second buffer
//!    (side by side on two threads, one after the other on one: the same sums), then
//!    `F += second`; then the seed's centroid-form volume term, which is not a sum
//!    over independent halves, over all tets.
//! 2. **Integration**: symplectic (semi-implicit) Euler as the seed,
//!    `v += h F / m`, `x += h v`, for free nodes only (MODEL.md 2.4) ([`super::integrate`]).
//!    With `backward_euler` (FEM materials), stages 1 and 2 are one implicit solve
//!    ([`super::implicit`]): the elastic forces at the end of the substep, the other
//!    terms at its start, the tools' contact inside the solve.
//! 3. **Constraint preparation**, once per substep, for each [`Constraint`] of the
//!    plan: the contact broad phase (tool poses interpolated to the substep,
//!    candidates from the predicted positions), the best-fit rotation of `corotated`
//!    bending.
//! 4. **Sweeps**, up to `iterations`, each running the plan's constraints in order
//!    (length, then bending, then contact); a sweep that finds nothing violated ends
//!    the loop early (MODEL.md 3.1 to 3.3).
//! 5. **Velocity update**, when the plan has a constraint: `v = (x - x_before) / h`,
//!    the seed's "correct the position and velocity of the node"; then containment
//!    of non-finite nodes ([`super::integrate::quarantine`]).
//! 6. **Reactions**: tool forces and the support reaction from the corrections.
//!
//! A term or constraint that is off is not in the plan, so it costs nothing, not
//! even a branch per element. A new force term is a file in [`super::forces`] and a
//! variant of [`Term`]; a new constraint, a file in [`super::constraints`] and a
//! variant of [`Constraint`]; a new FEM energy, a file in [`super::fem`].

use super::constraints::{BendLimit, Constraint, LengthLimit, Limits, ToolContact};
use super::fem::FemModel;
use super::forces::{
    DampingTerm, External, FemTerm, SpringTerm, Term, VolumeForm, VolumeSpring, VolumeTerm,
};
use super::{Integrator, Params};

/// A stage of the step, as its time is counted ([`StageTimes`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Gravity, drag, loads.
    External,
    /// The spring term (with its fused damping).
    Springs,
    /// The damping term alone.
    Damping,
    /// The volume terms.
    Volume,
    /// The FEM term (explicit).
    Fem,
    /// The backward Euler solve, less the force terms it evaluates.
    Implicit,
    /// The symplectic Euler update.
    Integrate,
    /// The contact broad phase.
    ContactBroad,
    /// The length constraint sweeps.
    Length,
    /// The bending constraint sweeps and the best-fit rotation.
    Bending,
    /// The contact projection sweeps.
    Contact,
    /// The velocity update and containment.
    Velocity,
}

impl Stage {
    /// Every stage, in the order of a substep.
    pub const ALL: [Stage; 12] = [
        Stage::External,
        Stage::Springs,
        Stage::Damping,
        Stage::Volume,
        Stage::Fem,
        Stage::Implicit,
        Stage::Integrate,
        Stage::ContactBroad,
        Stage::Length,
        Stage::Bending,
        Stage::Contact,
        Stage::Velocity,
    ];

    /// Its name in reports and CSV columns.
    pub fn name(self) -> &'static str {
        match self {
            Stage::External => "external",
            Stage::Springs => "springs",
            Stage::Damping => "damping",
            Stage::Volume => "volume",
            Stage::Fem => "fem",
            Stage::Implicit => "implicit",
            Stage::Integrate => "integrate",
            Stage::ContactBroad => "contact_broad",
            Stage::Length => "length",
            Stage::Bending => "bending",
            Stage::Contact => "contact",
            Stage::Velocity => "velocity",
        }
    }
}

/// Time spent in each stage (seconds), accumulated while
/// [`super::Simulation::profile`] is `Some`. The force terms are timed in each half
/// and the halves' times added: on two threads they are CPU time, not wall time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes(pub [f64; Stage::ALL.len()]);

impl StageTimes {
    /// The time of `stage`.
    pub fn get(&self, stage: Stage) -> f64 {
        self.0[stage as usize]
    }

    /// Adds `secs` to `stage`.
    pub fn add(&mut self, stage: Stage, secs: f64) {
        self.0[stage as usize] += secs;
    }

    /// Every time multiplied by `k` (e.g. to a mean per step in ms).
    pub fn scaled(&self, k: f64) -> StageTimes {
        StageTimes(self.0.map(|v| v * k))
    }

    /// The force stages together (external, the internal terms, and the implicit
    /// solve, which integrates too).
    pub fn forces(&self) -> f64 {
        [
            Stage::External,
            Stage::Springs,
            Stage::Damping,
            Stage::Volume,
            Stage::Fem,
            Stage::Implicit,
        ]
        .iter()
        .map(|&s| self.get(s))
        .sum()
    }

    /// The sum over the stages.
    pub fn total(&self) -> f64 {
        self.0.iter().sum()
    }

    /// `(stage, time)` in the order of a substep.
    pub fn iter(&self) -> impl Iterator<Item = (Stage, f64)> + '_ {
        Stage::ALL.iter().map(|&s| (s, self.get(s)))
    }
}

/// What a substep runs, built from the parameters ([`Plan::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Gravity, drag and loads.
    pub external: External,
    /// The internal force terms over the two halves, in order.
    pub terms: Vec<Term>,
    /// The seed's centroid-form volume term (its `k3`), after the halves.
    pub centroid_volume: Option<f64>,
    /// Backward Euler (FEM materials) in place of stages 1 and 2's explicit form.
    pub implicit: bool,
    /// The position constraints, swept in order.
    pub constraints: Vec<Constraint>,
    /// Most sweeps per substep.
    pub iterations: u32,
}

impl Plan {
    /// The plan of `p`, with the contact constraint when the scene has tools.
    /// `edges_are_springs`: the model's springs are exactly its tets' edges
    /// ([`crate::sim::fem::FemTets::edge_spring`]), so that the linear damping of a
    /// stable Neo-Hookean material under symplectic Euler runs inside the FEM lane
    /// kernel ([`FemTerm::damping`]) instead of as a pass over the springs of its own.
    pub fn new(p: &Params, has_tools: bool, edges_are_springs: bool) -> Plan {
        let implicit = p.integrator == Integrator::BackwardEuler && p.fem.is_some();
        let fused = match (p.fem, p.damping) {
            (Some(m), Some(d)) => {
                edges_are_springs && !implicit && m.model == FemModel::NeoHookean && d.b1 == 0.0
            }
            _ => false,
        };
        let mut terms = Vec::new();
        match (p.fem, p.damping) {
            (None, damping) => terms.push(Term::Springs(SpringTerm {
                law: p.spring,
                damping,
            })),
            (Some(_), Some(damping)) if !fused => {
                terms.push(Term::Damping(DampingTerm { damping }))
            }
            (Some(_), _) => {}
        }
        let mut centroid_volume = None;
        match p.volume {
            Some(VolumeSpring {
                form: VolumeForm::Gradient,
                k3,
            }) => terms.push(Term::Volume(VolumeTerm { k3 })),
            Some(VolumeSpring {
                form: VolumeForm::SeedCentroid,
                k3,
            }) => centroid_volume = Some(k3),
            None => {}
        }
        if let Some(m) = &p.fem {
            let mut t = FemTerm::new(m);
            if fused {
                t.damping = p.damping.map(|d| d.b0);
            }
            terms.push(Term::Fem(t));
        }
        let mut constraints = Vec::new();
        if let Some(tau0) = p.tau0 {
            constraints.push(Constraint::Length(LengthLimit { tau0 }));
        }
        if let Some((delta0, mode)) = p.bending {
            constraints.push(Constraint::Bending(BendLimit { delta0, mode }));
        }
        if has_tools {
            constraints.push(Constraint::Contact(ToolContact));
        }
        Plan {
            external: External {
                gravity: p.gravity,
                drag: p.drag,
            },
            terms,
            centroid_volume,
            implicit,
            constraints,
            iterations: p.iterations.max(1),
        }
    }

    /// The seed's limits for the quick check ([`crate::sim::constraints::Limits`]),
    /// when the plan has any and they come before every other constraint (as
    /// [`Plan::new`] orders them), so that the check at the start of a round sees
    /// the positions their sweeps would.
    pub fn limits(&self) -> Option<Limits> {
        let lead = self.constraints.iter().take_while(|c| c.is_limit()).count();
        if lead == 0 || self.constraints[lead..].iter().any(|c| c.is_limit()) {
            return None;
        }
        let mut l = Limits {
            length: None,
            bending: None,
        };
        for c in &self.constraints[..lead] {
            match *c {
                Constraint::Length(x) => l.length = Some(x),
                Constraint::Bending(x) => l.bending = Some(x),
                Constraint::Contact(_) => {}
            }
        }
        Some(l)
    }

    /// The stages this plan runs, in order (for reports: what a step costs is the
    /// sum of these).
    pub fn stages(&self) -> Vec<Stage> {
        let mut out = vec![Stage::External];
        out.extend(
            self.terms
                .iter()
                .filter(|t| !(self.implicit && matches!(t, Term::Fem(_))))
                .map(|t| t.stage()),
        );
        if self.centroid_volume.is_some() && !out.contains(&Stage::Volume) {
            out.push(Stage::Volume);
        }
        out.push(if self.implicit {
            Stage::Implicit
        } else {
            Stage::Integrate
        });
        for c in &self.constraints {
            if c.prepare_stage() != c.stage() {
                out.push(c.prepare_stage());
            }
        }
        out.extend(self.constraints.iter().map(|c| c.stage()));
        if !self.constraints.is_empty() {
            out.push(Stage::Velocity);
        }
        out
    }
}
