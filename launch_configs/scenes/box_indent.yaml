# A soft block (40 x 40 x 20 mm, liver-like E = 5 kPa, nu = 0.45) fixed at its
# bottom, indented 3 mm at its centre by a rigid ball of radius 8 mm, then held.
# SI units throughout.
name: box_indent
description: Ball indentation of a block fixed at its base, under gravity.
mesh:
  box: { min: [0, 0, 0], max: [0.04, 0.04, 0.02], cells: [16, 16, 8], split: six }
mass: { density: 1000 }
fixed:
  - plane: { point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }
material:
  # Springs calibrated from Young's modulus (Lloyd et al. 2007); the volume springs
  # supply the bulk stiffness for nu = 0.45.
  young_modulus: 5000
  poisson_ratio: 0.45
  calibration: lloyd
  spring: { law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }
  damping: { b0: 0.002, b1: 0 }
  # Quasi-static settling of the slow modes (not in the seed's model).
  drag: 20
constraints:
  length: { tau0: 0.3 }
  iterations: 10
solver: { dt: 0.001, substeps: 4 }
gravity: [0, 0, -9.81]
tools:
  - name: probe
    shape: { ball: { radius: 0.008 } }
    contact: { compliance: 0, margin: 0.001 }
    trajectory:
      - { t: 0.0, position: [0.02, 0.02, 0.0285] }
      - { t: 0.2, position: [0.02, 0.02, 0.0285] }
      - { t: 1.2, position: [0.02, 0.02, 0.025] }
