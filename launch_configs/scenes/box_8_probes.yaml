# The box_rig block (40 x 40 x 20 mm, E = 5 kPa, nu = 0.45, bottom fixed, stable
# Neo-Hookean FEM, 3,000 tetrahedra) pressed by eight streamed ball probes at once,
# as a multi-finger rig or eight instruments would: poses on
# <namespace>/tool/probe<k>/pose, wrenches back on <namespace>/tool/probe<k>/wrench,
# k = 0..7. Each probe (radius 3 mm) is coupled to its device by the default virtual
# coupling. `palpate bench soak` streams all eight at 1 kHz for as long as it is
# asked. SI units.
name: box_8_probes
description: A soft block pressed by eight streamed ball probes.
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
  - name: probe0
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
  - name: probe1
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
  - name: probe2
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
  - name: probe3
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
  - name: probe4
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
  - name: probe5
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
  - name: probe6
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
  - name: probe7
    shape: { ball: { radius: 0.003 } }
    contact: { compliance: 0, margin: 0.001 }
    pose_timeout: 0.5
