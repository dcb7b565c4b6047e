//! Criterion benches of the step and of each hot kernel, on the seed-size model
//! (`seed_example`, 512 nodes, 2,058 tets) and on a box of about 20,000 tets
//! (`launch_configs/scenes/box20k_indent.yaml`: 24 x 12 x 12 cells, Kuhn split,
//! 20,736 tets; 1 ms steps of 4 substeps), with a ball tool far away and pressed 3 mm
//! into the top; and the performance comparison's common scene
//! (`launch_configs/scenes/common_block.yaml`, 12,000 tets, its recommended material:
//! stable Neo-Hookean FEM at 2 substeps; the ball pressed 5 mm, and without the ball)
//! on one and two threads, with its whole force pass (external, edge damping and the
//! FEM pass) and bending sweep as kernels, and stable Neo-Hookean's force pass
//! alone, and with the edge damping inside it against the two passes one after the
//! other (`kernel_fem`).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use palpate::mesh::Vec3;
use palpate::scene;
use palpate::sim::constraints::{bending_sweep, length_sweep};
use palpate::sim::fem::neo_hookean::{force_blocks, force_blocks_damped};
use palpate::sim::fem::{force_range, FemModel, FemTets};
use palpate::sim::forces::damping::linear_range;
use palpate::sim::forces::{
    spring_pass, spring_range, volume_gradient_pass, CubicLinearLaw, Damping, ZeroLaw,
};
use palpate::sim::lanes::{NodeForce, NodeRow};
use std::hint::black_box;
use std::path::Path;

fn scenario(name: &str, contact: bool) -> scene::Scenario {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    match name {
        "seed_example" => {
            // The bundled scene (mm) plus a ball of radius 8 mm, 2 mm into the top or 1 m away.
            let text =
                std::fs::read_to_string(root.join("launch_configs/scenes/seed_example.yaml"))
                    .unwrap();
            let z = if contact { 26 } else { 1000 };
            let text = format!("{text}tools:\n  - name: probe\n    shape: {{ ball: {{ radius: 8 }} }}\n    contact: {{ margin: 1 }}\n    trajectory:\n      - {{ t: 0, position: [0, 0, {z}] }}\n");
            let mut sc =
                scene::from_str(&text, "seed_example", &root.join("launch_configs/scenes"))
                    .unwrap();
            // Settle the load a little so the constraints have work to do.
            for _ in 0..50 {
                sc.sim.step();
            }
            sc
        }
        _ => {
            // The bundled 20,000-tet block; the ball pressed in (0.6 s of its
            // trajectory) or moved 1 m away.
            let mut sc = palpate::bench::accuracy::load_scene(root, "box20k_indent").unwrap();
            if contact {
                for _ in 0..600 {
                    sc.drive_tools();
                    sc.sim.step();
                }
            } else {
                sc.trajectories[0] = None;
                sc.sim.contact.tools[0].teleport(nalgebra::Isometry3::translation(0.06, 0.03, 1.0));
                for _ in 0..5 {
                    sc.sim.step();
                }
            }
            sc
        }
    }
}

fn bench_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    g.sample_size(30);
    for contact in [false, true] {
        let mut sc = scenario("seed_example", contact);
        let label = if contact {
            "seed_example_tool_in_contact"
        } else {
            "seed_example_tool_far"
        };
        g.bench_function(label, |b| b.iter(|| black_box(sc.sim.step())));
    }
    {
        // The same box with no tool at all: the baseline that a far tool must match.
        let mut sc = scenario("box20k", false);
        sc.sim.contact.tools.clear();
        g.bench_function("box20k_no_tool", |b| b.iter(|| black_box(sc.sim.step())));
        let mut sc = scenario("seed_example", false);
        sc.sim.contact.tools.clear();
        g.bench_function("seed_example_no_tool", |b| {
            b.iter(|| black_box(sc.sim.step()))
        });
    }
    for contact in [false, true] {
        let mut sc = scenario("box20k", contact);
        let label = if contact {
            "box20k_tool_in_contact"
        } else {
            "box20k_tool_far"
        };
        g.bench_function(label, |b| b.iter(|| black_box(sc.sim.step())));
    }
    g.finish();
}

fn bench_kernels(c: &mut Criterion) {
    let mut g = c.benchmark_group("kernel");
    g.sample_size(50);
    for name in ["seed_example", "box20k"] {
        let sc = scenario(name, false);
        let m = &sc.sim.model;
        let x = sc.sim.state.x.clone();
        let v = sc.sim.state.v.clone();
        let mut f = vec![Vec3::zeros(); x.len()];
        let law = CubicLinearLaw {
            k1: 1.0,
            k2: 1e5,
            dl_c: 1e-3,
        };
        let d = Damping { b0: 0.01, b1: 0.0 };
        g.bench_with_input(BenchmarkId::new("springs", name), &(), |b, _| {
            b.iter(|| spring_pass::<_, false>(law, d, 1e-3, &m.springs, &x, &v, &mut f))
        });
        g.bench_with_input(BenchmarkId::new("springs_damped", name), &(), |b, _| {
            b.iter(|| spring_pass::<_, true>(law, d, 1e-3, &m.springs, &x, &v, &mut f))
        });
        // A FEM material's springs only damp: the general damping pass (square root,
        // speed-dependent coefficient) against the linear one (b1 = 0).
        let ns = m.springs.ends.len();
        g.bench_with_input(BenchmarkId::new("damping_general", name), &(), |b, _| {
            b.iter(|| spring_range::<_, true>(ZeroLaw, d, 1e-3, &m.springs, 0..ns, &x, &v, &mut f))
        });
        g.bench_with_input(BenchmarkId::new("damping_linear", name), &(), |b, _| {
            b.iter(|| linear_range(d.b0, 1e-3, &m.springs, 0..ns, &x, &v, &mut f))
        });
        g.bench_with_input(BenchmarkId::new("volume_gradient", name), &(), |b, _| {
            b.iter(|| volume_gradient_pass(1.0, &m.tets, &x, &mut f))
        });
        let mut xs = x.clone();
        let mut sup = Vec3::zeros();
        g.bench_with_input(BenchmarkId::new("length_sweep", name), &(), |b, _| {
            b.iter(|| length_sweep(0.2, &m.springs, &m.inv_mass, &m.mass, &mut xs, &mut sup))
        });
    }
    g.finish();
    // Stable Neo-Hookean's explicit force pass on the common block (12,000 tets), at
    // a settled state.
    let mut g = c.benchmark_group("kernel_fem");
    g.sample_size(50);
    let sc = common(false);
    let m = &sc.sim.model;
    let x = sc.sim.state.x.clone();
    let mut f = vec![Vec3::zeros(); x.len()];
    let mat = sc.sim.params.fem.expect("common_block is FEM");
    let tets = FemTets::prepare(m, &mat);
    let mut rot = tets.rotation.clone();
    let mut r = tets.r.clone();
    g.bench_function("neo_hookean_scalar", |b| {
        b.iter(|| {
            force_range::<false>(
                FemModel::NeoHookean,
                tets.materials_of(0..m.tets.nodes.len()),
                &m.tets.nodes,
                (&tets.dm_inv, &tets.volume),
                &mut rot,
                &mut r,
                &x,
                &mut f,
            )
        })
    });
    // The same forces through the lane kernel, over the two halves as the step
    // runs it, the node rows filled first (as the step does, once for both).
    let (ba, bb) = tets.blocks.split_at(tets.blocks_a);
    let (ta, tb) = tets.lane_tets.split_at(tets.lane_tets.len() / 2);
    let v = sc.sim.state.v.clone();
    let mut rows = Vec::new();
    let mut acc = vec![NodeForce::default(); x.len()];
    let rest = &m.mesh.nodes;
    g.bench_function("neo_hookean_lanes", |b| {
        b.iter(|| {
            NodeRow::fill(&mut rows, rest, &x, &v);
            force_blocks(ta, ba, &rows, &mut acc, &mut f);
            force_blocks(tb, bb, &rows, &mut acc, &mut f);
        })
    });
    // With the scene's linear edge damping inside the lane kernel, as the step runs
    // it, against the kernel above plus the damping pass.
    let d = sc.sim.params.damping.expect("common_block damps");
    let h = sc.sim.params.dt / f64::from(sc.sim.params.substeps);
    let mut damped = FemTets::prepare(m, &mat);
    assert!(damped.set_edge_damping(m, d.b0, h));
    let (ea, eb) = damped.edge_damping.split_at(damped.blocks_a);
    g.bench_function("neo_hookean_lanes_damped", |b| {
        b.iter(|| {
            NodeRow::fill(&mut rows, rest, &x, &v);
            force_blocks_damped(ta, ba, ea, &rows, &mut acc, &mut f);
            force_blocks_damped(tb, bb, eb, &rows, &mut acc, &mut f);
        })
    });
    let ns = m.springs.ends.len();
    g.bench_function("neo_hookean_lanes_then_damping", |b| {
        b.iter(|| {
            NodeRow::fill(&mut rows, rest, &x, &v);
            force_blocks(ta, ba, &rows, &mut acc, &mut f);
            force_blocks(tb, bb, &rows, &mut acc, &mut f);
            linear_range(d.b0, h, &m.springs, 0..ns, &x, &v, &mut f);
        })
    });
    g.finish();
}

fn common(tool: bool) -> scene::Scenario {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut sc = scene::load(root.join("launch_configs/scenes/common_block.yaml")).unwrap();
    if !tool {
        sc.sim.contact.tools.clear();
        sc.trajectories.clear();
        sc.pose_timeouts.clear();
    }
    // 0.6 s: the ball has pressed its 5 mm and holds.
    for _ in 0..600 {
        sc.drive_tools();
        sc.sim.step();
    }
    sc
}

fn bench_common(c: &mut Criterion) {
    let mut g = c.benchmark_group("common_block");
    g.sample_size(20);
    for tool in [true, false] {
        let base = common(tool);
        for threads in [1, 2] {
            let mut sc = base.clone();
            sc.sim.set_threads(threads).unwrap();
            let label = format!(
                "step_{}_{threads}thread",
                if tool { "ball_5mm" } else { "no_tool" }
            );
            g.bench_function(label, |b| {
                b.iter(|| {
                    sc.drive_tools();
                    black_box(sc.sim.step())
                })
            });
            if tool {
                g.bench_function(format!("forces_{threads}thread"), |b| {
                    b.iter(|| black_box(sc.sim.compute_forces()))
                });
            }
        }
        if tool {
            let m = &base.sim.model;
            let mut xs = base.sim.state.x.clone();
            let mut sup = Vec3::zeros();
            let delta0 = 30f64.to_radians();
            g.bench_function("bending_sweep", |b| {
                b.iter(|| {
                    bending_sweep(
                        delta0,
                        None,
                        &m.springs,
                        &m.inv_mass,
                        &m.mass,
                        &mut xs,
                        &mut sup,
                    )
                })
            });
            g.bench_function("length_sweep", |b| {
                b.iter(|| length_sweep(0.2, &m.springs, &m.inv_mass, &m.mass, &mut xs, &mut sup))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_step, bench_kernels, bench_common);
criterion_main!(benches);
