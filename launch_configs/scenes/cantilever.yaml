# A beam (60 x 10 x 10 mm) fixed at x = 0, sagging under gravity: a slender-beam
# check against Euler-Bernoulli (tip deflection q L^4 / (8 E I) = 3.8 mm here).
# SI units throughout. E = 500 kPa (stiff tissue, e.g. tendon-like), nu = 0.45.
name: cantilever
description: Cantilever beam fixed at one end, under gravity.
mesh:
  box: { min: [0, 0, 0], max: [0.06, 0.01, 0.01], cells: [12, 2, 2], split: six }
mass: { density: 1000 }
fixed:
  - plane: { point: [0, 0, 0], normal: [1, 0, 0], tolerance: 1.0e-9 }
material:
  young_modulus: 500000
  poisson_ratio: 0.45
  spring: { law: linear }
  damping: { b0: 0.01, b1: 0 }
  drag: 20
constraints:
  length: { tau0: 0.2 }
  bending: { delta0_deg: 30, mode: world }
  iterations: 10
solver: { dt: 0.001, substeps: 20 }
gravity: [0, 0, -9.81]
