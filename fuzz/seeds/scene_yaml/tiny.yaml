name: tiny
mesh:
  box: { min: [0, 0, 0], max: [0.01, 0.01, 0.01], cells: [1, 1, 1], split: six }
mass: { density: 1000 }
fixed:
  - plane: { point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }
material:
  young_modulus: 5000
  poisson_ratio: 0.45
  spring: { law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }
constraints:
  length: { tau0: 0.3 }
solver: { dt: 0.001, substeps: 1 }
tools:
  - name: probe
    shape: { ball: { radius: 0.002 } }
    trajectory:
      - { t: 0.0, position: [0.005, 0.005, 0.012] }
      - { t: 0.002, position: [0.005, 0.005, 0.009] }
