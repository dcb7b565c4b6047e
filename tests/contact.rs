//! Tool-tissue contact: the force the operator feels, checked against physics.

mod common;
use common::*;
use palpate::mesh::Vec3;
use palpate::scene::{self, Scenario};
use std::path::Path;

fn block(
    cells: [usize; 3],
    size: [f64; 3],
    extra_material: &str,
    tool: &str,
    solver: &str,
) -> Scenario {
    let y = format!(
        "name: block
mesh:
  box: {{ min: [0, 0, 0], max: [{}, {}, {}], cells: [{}, {}, {}] }}
mass: {{ density: 1000 }}
fixed:
  - plane: {{ point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }}
material:
  young_modulus: 5000
{extra_material}
solver: {solver}
constraints: {{ iterations: 4 }}
tools:
{tool}
",
        size[0], size[1], size[2], cells[0], cells[1], cells[2]
    );
    scene::from_str(&y, "block", Path::new(".")).unwrap_or_else(|e| panic!("{e}\n{y}"))
}

fn run(sc: &mut Scenario, steps: usize) {
    for _ in 0..steps {
        sc.drive_tools();
        sc.sim.step();
    }
}

#[test]
fn box_indent_balances_tool_force_support_and_gravity() {
    let mut sc = scene::load(scene("box_indent")).unwrap();
    run(&mut sc, 3000);
    let t = &sc.sim.contact.tools[0];
    let f = Vec3::from(t.output.force);
    // The ball presses down (-z); the tissue pushes it back up.
    assert!(f.z > 0.05, "tool force {f:?}");
    let weight = sc.sim.params.gravity * sc.sim.model.total_mass;
    let support = sc.sim.support_reaction;
    let residual = (support - f + weight).norm();
    let largest = support.norm().max(f.norm()).max(weight.norm());
    assert!(residual <= 0.01 * largest, "balance residual {residual} of {largest}: support {support:?}, tool {f:?}, weight {weight:?}");
    assert!(t.output.contact_points > 0);
    assert!(
        (t.output.depth - 0.0035).abs() < 1e-3,
        "depth {}",
        t.output.depth
    );
}

#[test]
fn force_grows_monotonically_with_depth() {
    // Static indentation at increasing depths, each settled.
    let mut sc = scene::load(scene("box_indent")).unwrap();
    let top = 0.02;
    let r = 0.008;
    let mut forces = vec![];
    for depth in [0.0005, 0.001, 0.0015, 0.002, 0.0025] {
        let pose = nalgebra::Isometry3::translation(0.02, 0.02, top + r - depth);
        sc.trajectories[0] = None;
        sc.sim.contact.tools[0].set_pose(pose);
        for _ in 0..400 {
            sc.sim.step();
        }
        forces.push(sc.sim.contact.tools[0].output.force[2]);
    }
    for w in forces.windows(2) {
        assert!(w[1] > w[0], "force not increasing with depth: {forces:?}");
    }
}

#[test]
fn linear_law_at_small_strain_has_the_hertz_shape() {
    // Half-space-like block 20 x 20 x 10 mm (1.25 mm cells), linear springs calibrated
    // from E = 5 kPa (springs alone: nu = 1/4), frictionless rigid ball R = 20 mm,
    // pressed quasi-statically to 0.6 mm (strain below 12 %).
    let r: f64 = 0.02;
    let dmax = 0.0006;
    let tool = format!(
        "  - name: ball
    shape: {{ ball: {{ radius: {r} }} }}
    trajectory:
      - {{ t: 0.0, position: [0.01, 0.01, {}] }}
      - {{ t: 2.0, position: [0.01, 0.01, {}] }}",
        0.01 + r,
        0.01 + r - dmax
    );
    let mut sc = block(
        [16, 16, 8],
        [0.02, 0.02, 0.01],
        "  spring: { law: linear }\n  damping: { b0: 0.001, b1: 0 }\n  drag: 40",
        &tool,
        "{ dt: 0.001, substeps: 4 }",
    );
    let (mut ld, mut lf) = (vec![], vec![]);
    for k in 0..2000 {
        sc.drive_tools();
        sc.sim.step();
        let t = &sc.sim.contact.tools[0];
        if k % 20 == 19 && t.output.depth > 0.05e-3 && t.output.force[2] > 0.0 {
            ld.push(t.output.depth.ln());
            lf.push(t.output.force[2].ln());
        }
    }
    assert!(sc.sim.measure().max_strain < 0.15);
    let n = ld.len() as f64;
    let (mx, my) = (ld.iter().sum::<f64>() / n, lf.iter().sum::<f64>() / n);
    let sxy: f64 = ld.iter().zip(&lf).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = ld.iter().map(|x| (x - mx) * (x - mx)).sum();
    let exponent = sxy / sxx;
    let c = (my - exponent * mx).exp();
    // F = 4/3 E* sqrt(R) d^1.5: the fitted effective modulus at the exponent 1.5 fit.
    let c15 = (lf.iter().zip(&ld).map(|(y, x)| y - 1.5 * x).sum::<f64>() / n).exp();
    let e_star = c15 / (4.0 / 3.0 * r.sqrt());
    eprintln!("Hertz fit: exponent {exponent:.3}, prefactor {c:.4e}; E* at exponent 1.5 = {e_star:.0} Pa (E/(1 - nu^2) = {:.0} Pa for nu = 1/4)", 5000.0 / (1.0 - 0.0625));
    assert!(
        (1.3..=1.7).contains(&exponent),
        "force-depth exponent {exponent}"
    );
    assert!(
        (0.5..2.0).contains(&(e_star / 5333.0)),
        "fitted E* {e_star}"
    );
}

#[test]
fn a_thin_capsule_between_surface_nodes_is_still_caught() {
    // 5 mm cells; a capsule of radius 0.4 mm along y at x = 2.5 mm (half-way between
    // node columns) pressed 1.5 mm into the top: no node ever enters it, so only the
    // tool-triangle contacts can stop it.
    let tool = "  - name: needle
    shape: { capsule: { half_height: 0.006, radius: 0.0004 } }
    trajectory:
      - { t: 0.0, position: [0.0125, 0.0125, 0.0205] }
      - { t: 0.3, position: [0.0125, 0.0125, 0.0189] }";
    let mut sc = block(
        [5, 5, 4],
        [0.025, 0.025, 0.02],
        "  spring: { law: linear }\n  damping: { b0: 0.002, b1: 0 }\n  drag: 40",
        tool,
        "{ dt: 0.001, substeps: 4 }",
    );
    run(&mut sc, 600);
    let t = &sc.sim.contact.tools[0];
    assert!(
        t.output.force[2] > 1e-4,
        "the needle was not caught: force {:?}",
        t.output.force
    );
    assert!(t.output.contact_points > 0);
    // The surface under the needle went down with it.
    let top_min = sc
        .sim
        .model
        .mesh
        .surface_nodes
        .iter()
        .map(|&v| sc.sim.state.x[v as usize])
        .filter(|p| (p.x - 0.0125).abs() < 0.006 && (p.y - 0.0125).abs() < 0.007)
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    assert!(top_min < 0.0199, "surface did not move: {top_min}");
}

fn drag(friction: &str) -> (f64, f64) {
    let tool = format!(
        "  - name: ball
    shape: {{ ball: {{ radius: 0.005 }} }}
    contact: {{ {friction} }}
    trajectory:
      - {{ t: 0.0, position: [0.01, 0.015, 0.0152] }}
      - {{ t: 0.2, position: [0.01, 0.015, 0.0142] }}
      - {{ t: 0.3, position: [0.01, 0.015, 0.0142] }}
      - {{ t: 0.6, position: [0.013, 0.015, 0.0142] }}"
    );
    let mut sc = block(
        [12, 12, 4],
        [0.03, 0.03, 0.01],
        "  spring: { law: linear }\n  damping: { b0: 0.002, b1: 0 }\n  drag: 40",
        &tool,
        "{ dt: 0.001, substeps: 4 }",
    );
    run(&mut sc, 600);
    // Mean x displacement of the top nodes that were under the ball before the drag.
    let (mut sum, mut n) = (0.0, 0);
    for &v in &sc.sim.model.mesh.surface_nodes {
        let p0 = sc.sim.model.mesh.nodes[v as usize];
        if p0.z > 0.0099 && ((p0.x - 0.01).powi(2) + (p0.y - 0.015).powi(2)).sqrt() < 0.002 {
            sum += sc.sim.state.x[v as usize].x - p0.x;
            n += 1;
        }
    }
    assert!(n > 0);
    (sum / n as f64, sc.sim.contact.tools[0].output.force[0])
}

#[test]
fn friction_drags_the_surface_and_without_it_the_ball_slides() {
    let (dx_f, fx_f) = drag("friction: { static: 1.0, kinetic: 0.8 }");
    let (dx_0, fx_0) = drag("compliance: 0");
    eprintln!("surface x-displacement under the ball: with friction {dx_f:e} m, without {dx_0:e} m; tool fx {fx_f:e} / {fx_0:e} N");
    assert!(
        dx_f > 0.4e-3,
        "friction should drag the surface along: {dx_f}"
    );
    assert!(
        dx_f > 3.0 * dx_0.abs(),
        "friction {dx_f} vs frictionless {dx_0}"
    );
    // Dragged towards +x, the tissue holds the ball back.
    assert!(
        fx_f < 0.0 && fx_f.abs() > 3.0 * fx_0.abs(),
        "fx with friction {fx_f}, without {fx_0}"
    );
}

#[test]
fn a_tool_teleported_into_the_organ_stays_finite_and_bounded() {
    let mut sc = scene::load(scene("seed_example")).unwrap();
    sc.sim.params.loads.clear();
    let tool = palpate::contact::Tool::new(
        "intruder",
        parry3d_f64::shape::SharedShape::ball(0.034),
        false,
        palpate::contact::ContactParams::default(),
        nalgebra::Isometry3::translation(0.0, 0.0, 0.0),
    );
    let (mesh_surface, mesh_nodes) = (
        sc.sim.model.mesh.surface.clone(),
        sc.sim.model.mesh.surface_nodes.clone(),
    );
    let mean_edge = sc.sim.model.springs.rest_length.iter().sum::<f64>()
        / sc.sim.model.springs.rest_length.len() as f64;
    sc.sim.contact = palpate::contact::ContactWorld::new(
        vec![tool],
        &mesh_surface,
        &mesh_nodes,
        &sc.sim.model.mesh.nodes,
        mean_edge,
    );
    sc.trajectories = vec![None];
    let mut worst_ke = 0.0f64;
    let mut worst_force = 0.0f64;
    for _ in 0..1000 {
        sc.sim.step();
        assert!(sc.sim.state.is_finite());
        worst_ke = worst_ke.max(sc.sim.energy().kinetic);
        worst_force = worst_force.max(Vec3::from(sc.sim.contact.tools[0].output.force).norm());
    }
    let m = &sc.sim.model;
    let h = sc.sim.params.dt;
    // Bound: every surface node pushed by max_push per iteration, every iteration.
    let bound =
        m.mass.iter().sum::<f64>() * 0.5 * mean_edge * sc.sim.params.iterations as f64 / (h * h);
    eprintln!("teleported ball: max kinetic energy {worst_ke:e} J, max force {worst_force:e} N (bound {bound:e})");
    assert!(worst_force.is_finite() && worst_force <= bound);
    // Kinetic energy stays below what the pushed nodes could get at max_push per step.
    let ke_bound = 0.5
        * m.mass.iter().sum::<f64>()
        * (0.5 * mean_edge * sc.sim.params.iterations as f64 / h).powi(2);
    assert!(
        worst_ke < ke_bound,
        "kinetic energy {worst_ke} vs bound {ke_bound}"
    );
    // The event is reported.
    let c = sc.sim.contact.tools[0].counters;
    eprintln!(
        "deep-penetration steps {}, steps limited by max_push {}",
        c.deep_penetration_steps, c.limited_steps
    );
    assert!(c.deep_penetration_steps > 0 && c.limited_steps > 0);
    assert!(worst_force > 0.0, "the ball never touched the surface");
}

#[test]
fn bad_poses_never_reach_the_physics() {
    use palpate::contact::pose::{validate_pose, PoseError};
    assert!(matches!(
        validate_pose([f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
        Err(PoseError::NonFinite { .. })
    ));
    assert!(matches!(
        validate_pose([0.0; 3], [0.0, 0.0, 0.0, 1.5]),
        Err(PoseError::NotUnit { .. })
    ));
    let e = scene::from_str(
        "name: t
mesh:
  box: { min: [0, 0, 0], max: [0.01, 0.01, 0.01], cells: [2, 2, 2] }
mass: { density: 1000 }
material:
  spring: { law: linear, k: 10 }
solver: { dt: 0.001 }
tools:
  - name: p
    shape: { ball: { radius: 0.001 } }
    trajectory:
      - { t: 0, position: [0, .nan, 0] }
",
        "t.yaml",
        Path::new("."),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("tools[0].trajectory") && e.contains("keyframe 0") && e.contains("position.y"),
        "{e}"
    );
}

#[test]
fn several_tools_and_a_triangle_mesh_tool_from_obj() {
    // A cube tool read from OBJ (1 cm, in mm with scale 0.001) and a ball, pressing
    // at two places of the same block: both feel the tissue.
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("cube.obj");
    let v = [
        [-5., -5., -5.],
        [5., -5., -5.],
        [5., 5., -5.],
        [-5., 5., -5.],
        [-5., -5., 5.],
        [5., -5., 5.],
        [5., 5., 5.],
        [-5., 5., 5.],
    ];
    let f = [
        [1, 3, 2],
        [1, 4, 3],
        [5, 6, 7],
        [5, 7, 8],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 4, 8],
        [3, 8, 7],
        [4, 1, 5],
        [4, 5, 8],
    ];
    let mut text = String::new();
    for p in v {
        text += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for t in f {
        text += &format!("f {} {} {}\n", t[0], t[1], t[2]);
    }
    std::fs::write(&obj, text).unwrap();
    let tools = format!(
        "  - name: cube
    shape: {{ mesh: {{ path: {}, scale: 0.001 }} }}
    trajectory:
      - {{ t: 0.0, position: [0.01, 0.015, 0.0155] }}
      - {{ t: 0.2, position: [0.01, 0.015, 0.0142] }}
  - name: ball
    shape: {{ ball: {{ radius: 0.004 }} }}
    contact: {{ filter_hz: 5 }}
    trajectory:
      - {{ t: 0.0, position: [0.022, 0.015, 0.0141] }}
      - {{ t: 0.2, position: [0.022, 0.015, 0.0131] }}",
        obj.display()
    );
    let mut sc = block(
        [12, 12, 4],
        [0.03, 0.03, 0.01],
        "  spring: { law: linear }\n  damping: { b0: 0.002, b1: 0 }\n  drag: 40",
        &tools,
        "{ dt: 0.001, substeps: 4 }",
    );
    assert!(sc.sim.contact.tools[0].is_mesh);
    let mut filtered_lag = false;
    for k in 0..400 {
        sc.drive_tools();
        sc.sim.step();
        let b = &sc.sim.contact.tools[1].output;
        if k == 150 && b.filtered_force[2] < 0.8 * b.force[2] {
            filtered_lag = true;
        }
    }
    let (c, b) = (
        &sc.sim.contact.tools[0].output,
        &sc.sim.contact.tools[1].output,
    );
    assert!(
        c.force[2] > 1e-3 && b.force[2] > 1e-3,
        "cube {:?} ball {:?}",
        c.force,
        b.force
    );
    // The 5 Hz low-pass lags the raw force while it rises, and has caught up after it
    // has been constant for a while (time constant 32 ms).
    assert!(filtered_lag, "the low-pass should lag the rising force");
    assert!(
        (b.filtered_force[2] - b.force[2]).abs() < 0.05 * b.force[2],
        "{:?} vs {:?}",
        b.filtered_force,
        b.force
    );
    // Balance with two tools (no gravity): support + both tool reactions = 0.
    let total: Vec3 = sc.sim.contact.total_tool_force();
    let residual = (sc.sim.support_reaction - total).norm();
    assert!(residual < 0.01 * total.norm(), "residual {residual}");
}
