//! The tool contact as a constraint stage (MODEL.md 3.3): its `prepare` is the
//! contact broad phase on the predicted positions (tool poses interpolated to the
//! substep, candidates collected), its projection moves the nodes and surface points
//! inside a tool out of it. The geometry and the projection live with the tools,
//! in [`crate::contact`]; this is the step's view of them.

/// The contact constraint of a plan (in it when the scene has tools).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ToolContact;

impl ToolContact {
    /// Once per substep: the broad phase.
    pub fn prepare(&self, cx: &mut super::Sweep) {
        cx.contact.prepare(
            cx.x,
            cx.x_before,
            &cx.model.inv_mass,
            cx.substep,
            cx.substeps,
        );
    }

    /// One sweep: projects every contact; returns how many were violated.
    pub fn project(&self, cx: &mut super::Sweep) -> u32 {
        let m = cx.model;
        cx.contact
            .project(cx.x, cx.x_before, &m.inv_mass, &m.mass, cx.h)
    }
}
