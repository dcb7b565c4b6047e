# The common scene of the performance comparison (README, "Fast and accurate"): a block
# 0.1 x 0.05 x 0.05 m of 20 x 10 x 10 cubic cells of 5 mm, each split into 6 tets
# (Kuhn split): 2,541 nodes, 12,000 tets, 15,540 springs; the 231 nodes at z = 0
# fixed; density 1000 kg/m^3, E = 5 kPa, nu = 0.45; gravity; 1 ms per step; a ball of
# radius 8 mm presses 5 mm into the top centre over the first 0.5 s and holds.
# The material is the one the docs recommend for 1 kHz: stable Neo-Hookean FEM per
# tet, symplectic Euler at 2 substeps, with the seed's damping and its length and
# bending constraints (README, "Materials"; 4 % off linear FEM under gravity, all of it
# geometric nonlinearity). `--set material.model=springs --set solver.substeps=4
# --set constraints.iterations=4` gives the seed's spring model (the `spring` key
# below, unused by the FEM model) at the setting the peers' figures were compared at.
# `palpate bench speed` measures it per material and setting, with and without the
# ball, on one and two threads, and at 40 x 20 x 20 cells (96,000 tets).
name: common_block
mesh:
  box: { min: [0, 0, 0], max: [0.1, 0.05, 0.05], cells: [20, 10, 10], split: six }
mass: { density: 1000 }
fixed:
  - plane: { point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }
material:
  model: neo_hookean
  young_modulus: 5000
  poisson_ratio: 0.45
  spring: { law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }
  damping: { b0: 0.002, b1: 0 }
  drag: 20
# The length limit is a guard against blow-ups, not the material: at 0.3 (that of
# the other bundled scenes) the ball's 5 mm press does not reach it on this split
# (0.402 N against the converged Neo-Hookean statics' 0.401 N); at 0.2 it did and
# added 4 % (0.418 N). On the five-tet split it is still reached there (+3 %).
constraints:
  length: { tau0: 0.3 }
  bending: { delta0_deg: 30, mode: world }
  iterations: 2
solver: { dt: 0.001, substeps: 2 }
gravity: [0, 0, -9.81]
tools:
  - name: probe
    shape: { ball: { radius: 0.008 } }
    contact: { compliance: 0, margin: 0.001 }
    trajectory:
      - { t: 0.0, position: [0.05, 0.025, 0.058] }
      - { t: 0.5, position: [0.05, 0.025, 0.053] }
