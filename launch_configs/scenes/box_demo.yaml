# The box_rig block with a scripted ball probe: `palpate serve` on this scene shows
# forces without a rig (wrenches on /palpate/tool/probe/wrench, and a status line
# per second on stderr). The probe presses 3 mm in 1 s, holds 1 s, releases, and
# repeats three times. SI units.
# Material: stable Neo-Hookean FEM per tet, the material the docs recommend for 1 kHz
# (README, "Materials"); `--set material.model=springs` gives the seed's springs (the
# `spring` key, unused by the FEM model).
name: box_demo
description: The box_rig block with a scripted probe pressing and releasing (no rig needed).
mesh:
  box: { min: [0, 0, 0], max: [0.04, 0.04, 0.02], cells: [10, 10, 5], split: six }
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
constraints:
  length: { tau0: 0.3 }
  iterations: 4
solver: { dt: 0.001, substeps: 2 }
gravity: [0, 0, -9.81]
tools:
  - name: probe
    shape: { ball: { radius: 0.008 } }
    contact: { compliance: 0, margin: 0.001 }
    trajectory:
      - { t: 0.0, position: [0.02, 0.02, 0.0285] }
      - { t: 1.0, position: [0.02, 0.02, 0.025] }
      - { t: 2.0, position: [0.02, 0.02, 0.025] }
      - { t: 3.0, position: [0.02, 0.02, 0.0285] }
      - { t: 3.5, position: [0.02, 0.02, 0.0285] }
      - { t: 4.5, position: [0.02, 0.02, 0.025] }
      - { t: 5.5, position: [0.02, 0.02, 0.025] }
      - { t: 6.5, position: [0.02, 0.02, 0.0285] }
      - { t: 7.0, position: [0.02, 0.02, 0.0285] }
      - { t: 8.0, position: [0.02, 0.02, 0.025] }
      - { t: 9.0, position: [0.02, 0.02, 0.025] }
      - { t: 10.0, position: [0.02, 0.02, 0.0285] }
