//! Contact against a physics reference: the static linear FEM solution with the
//! same frictionless contact ([`StaticFem::solve_contact`]: no node inside the
//! tool, nor a triangle's point between the nodes; for the ball's deeper presses also
//! the corotated energy's converged statics, [`StaticFem::nonlinear`]) against the explicit step's contact
//! and backward Euler's contact inside the solve, on the common block at small
//! strain (corotated FEM, which is linear FEM there; no strain or bend limits, which
//! are guards, not physics).
//!
//! Before backward Euler held the contact nodes inside its solve, its press force
//! was 40 % under the explicit one (the projection after the solve moved the contact
//! nodes alone); before the reference pushed the triangles next to a held node, it
//! was half the explicit force at 1 mm (the ball sank between the nodes).

use palpate::bench::accuracy::{run, spread};
use palpate::bench::model_error::{press_reference, press_reference_nonlinear};
use palpate::scene;

const EXPLICIT: [&str; 2] = ["solver.substeps=8", "constraints.iterations=6"];
const IMPLICIT: [&str; 5] = [
    "solver.integrator=backward_euler",
    "solver.substeps=1",
    "solver.newton_iterations=2",
    "solver.cg_tolerance=1e-6",
    "solver.cg_iterations=1000",
];

/// The reference's and the simulation's force on the tool (N) at the end of a press
/// ramped over 0.3 s and held 0.1 s.
fn press(tool: &str, setting: &[&str]) -> ([f64; 3], [f64; 3]) {
    let sc = block(tool, setting);
    let r = press_reference(&sc, 0.4).expect("an FEM material");
    assert!(r.penetration < 1e-9, "reference converged: {r:?}");
    (r.force.into(), simulate(sc))
}

/// The simulation's force on the tool (N) after 0.4 s.
fn simulate(mut sc: scene::Scenario) -> [f64; 3] {
    let out = run(&mut sc, 0.4);
    assert!(out.stable);
    out.force_vec.into()
}

/// The first tool's normal force (N) at each of the steps `from..steps` of a run of
/// `steps` steps.
fn normal_forces(sc: &mut scene::Scenario, steps: usize, from: usize) -> Vec<f64> {
    let mut f = Vec::new();
    for step in 0..steps {
        sc.drive_tools();
        sc.sim.step();
        if step >= from {
            f.push(sc.sim.contact.tools[0].output.force[2]);
        }
    }
    f
}

/// The common block, corotated (unless `setting` names another material), gravity
/// off, no limits, with `tool` and `setting`.
fn block(tool: &str, setting: &[&str]) -> scene::Scenario {
    let mut o: Vec<String> = vec![
        "material.model=corotated".into(),
        "gravity=[0, 0, 0]".into(),
        "constraints.length=null".into(),
        "constraints.bending=null".into(),
        format!("tools=[{tool}]"),
    ];
    o.extend(setting.iter().map(|s| s.to_string()));
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    scene::load_with(root.join("launch_configs/scenes/common_block.yaml"), &o)
        .expect("the common block loads")
}

fn ball(depth: f64) -> String {
    format!(
        "{{name: ball, shape: {{ball: {{radius: 0.008}}}}, trajectory: [{{t: 0, position: [0.05, 0.025, 0.058]}}, {{t: 0.3, position: [0.05, 0.025, {}]}}]}}",
        0.058 - depth
    )
}

const PLATE: &str = "{name: plate, shape: {cuboid: {half_extents: [0.08, 0.06, 0.01]}}, trajectory: [{t: 0, position: [0.05, 0.025, 0.0601]}, {t: 0.3, position: [0.05, 0.025, 0.0599]}]}";

fn close(what: &str, got: [f64; 3], want: [f64; 3], tol: f64) {
    let rel = (got[2] - want[2]).abs() / want[2].abs();
    eprintln!(
        "{what}: {:.5} N against {:.5} N ({:+.2} %)",
        got[2],
        want[2],
        100.0 * (got[2] / want[2] - 1.0)
    );
    assert!(
        rel <= tol,
        "{what}: normal force {:.5} N against the reference's {:.5} N ({:+.2} %)",
        got[2],
        want[2],
        100.0 * (got[2] / want[2] - 1.0)
    );
}

#[test]
fn plate_press_matches_static_fem_with_contact() {
    // A rigid plate 0.1 mm into the whole top (0.2 % strain): 231 nodes held.
    let (reference, explicit) = press(PLATE, &EXPLICIT[..]);
    assert!(reference[2] > 0.05, "the plate is pushed up: {reference:?}");
    close("symplectic Euler", explicit, reference, 0.01);
    let (_, implicit) = press(PLATE, &IMPLICIT[..]);
    close("backward Euler", implicit, reference, 0.01);
}

#[test]
fn ball_press_matches_static_fem_with_contact() {
    // The 8 mm ball 1 mm into the top centre of the 5 mm mesh.
    let tool = ball(0.001);
    let (reference, explicit) = press(&tool, &EXPLICIT[..]);
    close("symplectic Euler", explicit, reference, 0.05);
    let (_, implicit) = press(&tool, &IMPLICIT[..]);
    close("backward Euler", implicit, reference, 0.05);
}

/// The ball's force against depth, 0.5, 1.5 and 2 mm into the top centre
/// (symplectic Euler, 8 substeps, 6 iterations: converged, 20 iterations give the
/// same), against two static references with the same contact: linear FEM, and the
/// corotated energy's own converged statics ([`StaticFem::nonlinear`], a
/// quasi-Newton solve on that energy). Measured: against the nonlinear statics
/// -0.17 and -0.24 % at 0.5 and 1.5 mm; against linear FEM -2.3, -4.8 and -5.9 %:
/// the ball's few contact nodes take local strains of 10 to 40 %, and the gap is
/// the material's geometric nonlinearity, not the step's contact. So the force is
/// held to 2 % of the nonlinear statics, and to linear FEM at the 5 % up
/// to 1.5 mm and at 10 % at 2 mm. (The references' active-set solve, before the
/// augmented Lagrangian one of [`StaticFem::solve_contact`], once stopped on a
/// wrong set at 1.5 mm, 11 % over the converged one: the -13.8 % this test once
/// reported.) The recommended material, stable Neo-Hookean, against its
/// own converged statics at 0.5 and 1.5 mm: -0.31 and -0.35 %.
#[test]
fn ball_press_force_against_depth() {
    for (depth, linear_tol) in [(0.0005, 0.05), (0.0015, 0.05), (0.002, 0.10)] {
        let what = format!("{} mm", depth * 1e3);
        let sc = block(&ball(depth), &EXPLICIT[..]);
        let linear = press_reference(&sc, 0.4).expect("an FEM material");
        assert!(
            linear.penetration < 1e-9,
            "{what}: linear reference converged: {linear:?}"
        );
        let nonlinear = (depth < 0.0018).then(|| {
            let nl = press_reference_nonlinear(&sc, 0.4).expect("an FEM material");
            assert!(
                nl.penetration < 1e-9,
                "{what}: nonlinear reference converged: {nl:?}"
            );
            nl.force.into()
        });
        let explicit = simulate(sc);
        close(
            &format!("{what} against linear FEM"),
            explicit,
            linear.force.into(),
            linear_tol,
        );
        if let Some(nl) = nonlinear {
            close(
                &format!("{what} against the corotated statics"),
                explicit,
                nl,
                0.02,
            );
        }
        if depth < 0.0018 {
            // The recommended material, stable Neo-Hookean, against its own statics.
            let mut o = vec!["material.model=neo_hookean"];
            o.extend(EXPLICIT);
            let sc = block(&ball(depth), &o);
            let nl = press_reference_nonlinear(&sc, 0.4).expect("an FEM material");
            assert!(
                nl.penetration < 1e-9,
                "{what}: Neo-Hookean reference converged: {nl:?}"
            );
            close(
                &format!("{what} against the Neo-Hookean statics"),
                simulate(sc),
                nl.force.into(),
                0.02,
            );
        }
    }
}

/// Backward Euler pressing the ball 2 mm into the top of the image-derived mesh
/// (`organ_probe.yaml`, frictionless, gravity off; `bench model --case organ_press`)
/// at one and at three Newton iterations: the force is steady over the last 50 steps
/// of the hold (within 10 % of its mean) and within 25 % of the static reference with
/// the same contact. Before backward Euler kept the pushed triangle points in its
/// contact set and made the contact inelastic, the force alternated step by step
/// between 0.0006 and 0.0126 N (reference 0.0037 N), and with three iterations it
/// settled at 0.0106 N.
#[test]
fn backward_euler_press_on_the_image_mesh_is_steady() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for newton in [1, 3] {
        let o: Vec<String> = vec![
            "gravity=[0, 0, 0]".into(),
            "material.model=corotated".into(),
            "tools[0].contact={compliance: 0, margin: 0.001}".into(),
            "tools[0].trajectory=[{t: 0.0, position: [0.0, 0.0, 0.062]}, {t: 0.4, position: [0.0, 0.0, 0.0529]}]".into(),
            "solver.integrator=backward_euler".into(),
            "solver.substeps=1".into(),
            format!("solver.newton_iterations={newton}"),
        ];
        let mut sc = scene::load_with(root.join("launch_configs/scenes/organ_probe.yaml"), &o)
            .expect("the organ scene loads");
        let reference = press_reference(&sc, 0.6).expect("an FEM material").force.z;
        let forces = normal_forces(&mut sc, 600, 550);
        let mean = forces.iter().sum::<f64>() / forces.len() as f64;
        let (lo, hi) = forces
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), f| {
                (a.min(*f), b.max(*f))
            });
        eprintln!(
            "{newton} Newton iterations: {mean:.5} N (from {lo:.5} to {hi:.5}) against {reference:.5} N"
        );
        assert!(
            hi - lo <= 0.1 * mean.abs(),
            "{newton} iterations: the force varies from {lo} to {hi} N"
        );
        assert!(
            (mean / reference - 1.0).abs() <= 0.25,
            "{newton} iterations: {mean} N against the reference's {reference} N"
        );
    }
}

/// A straight press on a mirror-symmetric block: the five-tet split of the common
/// block (mirror-symmetric about the ball's axis, which the Kuhn split is not) at
/// the recommended setting (stable Neo-Hookean, symplectic Euler, 2 substeps, 2
/// iterations, the seed's damping and limits on), the ball 5 mm deep, gravity off,
/// the force averaged over the last 0.3 s of the hold. The static references with
/// the same contact on this mesh have no lateral force (linear FEM 4e-14 N of
/// 0.340 N, the Neo-Hookean statics 4e-14 N of 0.352 N); the simulation's is
/// 0.000 % of the normal force since the contact's triangles at one distance from
/// the tool are solved together (`contact::solve_group`). Held to the aim
/// of 0.2 %. Before, the triangle pass went in index order (0.47 %; reversing that
/// order flipped the sign), then from the tool outward taking each group of
/// triangles at one distance forward in one substep and backward in the next
/// (0.47 % at this setting, 0.00 % at 8 substeps and 6 iterations).
#[test]
fn a_straight_press_on_a_symmetric_block_has_little_lateral_force() {
    let o: Vec<String> = vec!["gravity=[0, 0, 0]".into(), "mesh.box.split=five".into()];
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut sc = scene::load_with(root.join("launch_configs/scenes/common_block.yaml"), &o)
        .expect("the common block loads");
    let (mut sum, mut n) = ([0.0f64; 3], 0);
    for k in 0..1000 {
        sc.drive_tools();
        let info = sc.sim.step();
        assert_eq!(info.quarantined, 0, "step {k}");
        if k >= 700 {
            let f = sc.sim.contact.tools[0].output.force;
            (0..3).for_each(|i| sum[i] += f[i]);
            n += 1;
        }
    }
    let f = sum.map(|v| v / n as f64);
    let lateral = f[0].hypot(f[1]) / f[2].abs();
    eprintln!(
        "five-tet press: normal {:.5} N, lateral {:.5} % of it",
        f[2],
        lateral * 100.0
    );
    assert!(f[2] > 0.05, "the ball presses: {f:?}");
    assert!(
        lateral <= 2e-3,
        "lateral {:.5} % of the normal force",
        lateral * 100.0
    );
}

/// The deep press: the ball 5 mm into the top centre (62 % of its radius; strains
/// to about 30 % under it) at the bundled setting (stable Neo-Hookean, symplectic
/// Euler, 2 substeps, 2 iterations, damping and limits on; gravity off), the ball
/// ramped over 0.5 s and held 0.1 s, against the converged stable Neo-Hookean
/// statics with the same contact ([`press_reference_nonlinear`], solved along the
/// ball's path), on both splits. Measured: Kuhn six-tet 0.4022 N against 0.4010 N
/// (+0.30 %), five-tet 0.3598 against 0.3519 N (+2.2 %: the length limit of 0.3 is
/// reached there; +2.5 % before the node contacts gave back the pushes they no
/// longer needed). Before the contact's triangles were anchored and solved in
/// groups (`contact` module docs): +0.02 % and +3.1 %. Linear FEM gives 0.381 and
/// 0.340 N: at this depth it is not the physics. Held to the 5 %. Until
/// the reference's contact was solved by the augmented Lagrangian method it did
/// not converge at this depth.
#[test]
fn a_deep_press_is_within_five_percent_of_the_neo_hookean_statics() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for split in ["six", "five"] {
        let o: Vec<String> = vec![
            "gravity=[0, 0, 0]".into(),
            format!("mesh.box.split={split}"),
        ];
        let sc = scene::load_with(root.join("launch_configs/scenes/common_block.yaml"), &o)
            .expect("the common block loads");
        let nl = press_reference_nonlinear(&sc, 0.6).expect("an FEM material");
        assert!(
            nl.penetration < 1e-9,
            "{split}: the Neo-Hookean statics converged: {} m left after {} steps",
            nl.penetration,
            nl.rounds
        );
        let mut sc = sc;
        let out = run(&mut sc, 0.6);
        assert!(out.stable, "{split}: stable");
        close(
            &format!("{split}-tet split, 5 mm, against the Neo-Hookean statics"),
            out.force_vec.into(),
            nl.force.into(),
            0.05,
        );
    }
}

/// A light press at the recommended setting (stable Neo-Hookean, symplectic Euler,
/// 2 substeps, 2 iterations, limits on; gravity off): the ball 0.5 and 1 mm into the
/// top centre, where it touches the faces around the centre node (the node itself
/// stays off the ball). Over the last 100 ms of the hold the force holds still
/// (standard deviation under 1 % of its mean; measured 0.08 and 0.10 %), its mean
/// is within the 5 % of the static linear FEM reference with the same
/// contact (measured +0.6 and +1.1 %: geometric nonlinearity) and within 1 % of
/// the Neo-Hookean statics with the same contact, the material's own energy
/// (measured 0.02132 and 0.05122 N, the statics' to the fourth digit). Before the
/// contact gave back a push a node no longer needs (`contact` module docs,
/// "Pushes taken back"), the prediction carried the centre node 32 um into the
/// ball each substep at 0.5 mm, its push stayed after the faces had taken it
/// clear, and the rest state sat 5.0 % under the Neo-Hookean statics (1.1 % at
/// 1 mm); before the triangle contacts were anchored, 5.6 and 2.9 %. While the
/// triangle pass skipped every triangle with a corner inside the tool, the centre
/// node slid and bounced on the ball at these depths: standard deviations of 25
/// and 34 %, the force at 1 mm ranging from 0.002 to 0.083 N tick to tick.
#[test]
fn a_light_press_is_steady() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for depth in [0.0005, 0.001] {
        let o: Vec<String> = vec![
            "gravity=[0, 0, 0]".into(),
            format!(
                "tools[0].trajectory=[{{t: 0, position: [0.05, 0.025, 0.058]}}, {{t: 0.3, position: [0.05, 0.025, {}]}}]",
                0.058 - depth
            ),
        ];
        let mut sc = scene::load_with(root.join("launch_configs/scenes/common_block.yaml"), &o)
            .expect("the common block loads");
        let reference = press_reference(&sc, 0.5).expect("an FEM material");
        assert!(
            reference.penetration < 1e-9,
            "reference converged: {reference:?}"
        );
        let nl = press_reference_nonlinear(&sc, 0.5).expect("an FEM material");
        assert!(
            nl.penetration < 1e-9,
            "Neo-Hookean statics converged: {nl:?}"
        );
        let f = normal_forces(&mut sc, 500, 400);
        let mean = f.iter().sum::<f64>() / f.len() as f64;
        let sd = spread(&f);
        let want = reference.force.z;
        let statics = nl.force.z;
        eprintln!(
            "{} mm: {mean:.5} N (sd {:.3} %) against linear FEM's {want:.5} N ({:+.2} %) \
             and the Neo-Hookean statics' {statics:.5} N ({:+.2} %)",
            depth * 1e3,
            100.0 * sd,
            100.0 * (mean / want - 1.0),
            100.0 * (mean / statics - 1.0)
        );
        assert!(
            mean > 0.0 && sd <= 0.01,
            "{} mm: the force's sd is {:.2} % of {mean} N",
            depth * 1e3,
            100.0 * sd
        );
        assert!(
            (mean / want - 1.0).abs() <= 0.05,
            "{} mm: {mean} N against the reference's {want} N",
            depth * 1e3
        );
        assert!(
            (mean / statics - 1.0).abs() <= 0.01,
            "{} mm: {mean} N against the Neo-Hookean statics' {statics} N",
            depth * 1e3
        );
    }
}
