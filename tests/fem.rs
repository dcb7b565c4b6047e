//! The FEM reference of the accuracy harness, validated against Euler-Bernoulli.

use palpate::bench::fem::StaticFem;
use palpate::mesh::generate::{box_grid, CellSplit};
use palpate::mesh::Vec3;

fn tip_deflection(cells: [usize; 3]) -> (f64, f64) {
    let (l, h) = (0.1, 0.01);
    let mesh = box_grid(Vec3::zeros(), Vec3::new(l, h, h), cells, CellSplit::Six).unwrap();
    let fixed: Vec<bool> = mesh.nodes.iter().map(|p| p.x < 1e-9).collect();
    let (e, nu, rho, g) = (1e6, 0.0, 1000.0, 9.81);
    // Lumped gravity.
    let mut f = vec![Vec3::zeros(); mesh.nodes.len()];
    for t in &mesh.tets {
        let p = t.map(|v| mesh.nodes[v as usize]);
        let vol = palpate::mesh::tet_volume(&p[0], &p[1], &p[2], &p[3]);
        for &v in t {
            f[v as usize].z -= rho * vol * g / 4.0;
        }
    }
    let sol = StaticFem::new(&mesh, e, nu, &fixed).solve(&f, 1e-10, 50_000);
    assert!(sol.residual < 1e-8, "CG did not converge: {}", sol.residual);
    let tip: Vec<usize> = (0..mesh.nodes.len())
        .filter(|&i| (mesh.nodes[i].x - l).abs() < 1e-9)
        .collect();
    let fem = tip.iter().map(|&i| sol.u[i].z).sum::<f64>() / tip.len() as f64;
    let q = rho * h * h * g;
    let i = h.powi(4) / 12.0;
    (fem, -q * l.powi(4) / (8.0 * e * i))
}

#[test]
fn fem_converges_to_euler_bernoulli() {
    // Linear tetrahedra are too stiff in bending on coarse meshes and converge as the
    // mesh is refined (nu = 0, slender beam L/h = 10).
    let (coarse, eb) = tip_deflection([10, 1, 1]);
    let (fine, _) = tip_deflection([80, 8, 8]);
    let (e_coarse, e_fine) = ((coarse / eb - 1.0).abs(), (fine / eb - 1.0).abs());
    eprintln!("FEM tip deflection: coarse {coarse:e} ({:+.1} %), fine {fine:e} ({:+.1} %), Euler-Bernoulli {eb:e}", 100.0 * (coarse / eb - 1.0), 100.0 * (fine / eb - 1.0));
    assert!(
        e_fine < 0.5 * e_coarse,
        "no convergence: {e_coarse} -> {e_fine}"
    );
    assert!(
        e_fine < 0.08,
        "fine-mesh FEM {fine} vs Euler-Bernoulli {eb}"
    );
}
