# A 120 x 60 x 60 mm block of 5 mm cells (20,736 tetrahedra), E = 5 kPa, nu = 0.45,
# fixed at its base, under gravity, every seed term and both constraints, indented
# 3 mm by a ball of radius 10 mm over 0.5 s: the 20,000-tet model of the accuracy
# harness and the criterion benches. SI units.
name: box20k_indent
mesh:
  box: { min: [0, 0, 0], max: [0.12, 0.06, 0.06], cells: [24, 12, 12] }
mass: { density: 1000 }
fixed:
  - plane: { point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }
material:
  young_modulus: 5000
  poisson_ratio: 0.45
  spring: { law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }
  damping: { b0: 0.002, b1: 0 }
  drag: 20
constraints:
  length: { tau0: 0.2 }
  bending: { delta0_deg: 30, mode: world }
  iterations: 4
solver: { dt: 0.001, substeps: 4 }
gravity: [0, 0, -9.81]
tools:
  - name: probe
    shape: { ball: { radius: 0.01 } }
    trajectory:
      - { t: 0.0, position: [0.06, 0.03, 0.07] }
      - { t: 0.5, position: [0.06, 0.03, 0.062] }
