# The seed example's model and constants (see seed_example.yaml, g-mm-s units) with
# a ball probe (radius 8 mm) streamed over ROS 2 instead of the scripted pull: the
# seed-size model of the latency measurement (tests/interop/latency.py). Poses on
# the wire are SI (metres), as ROS 2 is; the scene's units only govern this file.
name: seed_rig
description: The seed example's model with a ball probe streamed over ROS 2.
units: { length: mm, mass: g, time: s }
mesh:
  blob: { cells: 7, radii: [40, 30, 20], bend: 0.2 }
mass: { per_node: 1 }
fixed:
  - plane: { point: [0, 0, -15], normal: [0, 0, 1], tolerance: 0 }
material:
  # cubic_linear is the C1 reading of the seed's law; seed_literal (A = 3.5, B = 4)
  # is the discontinuous printed one.
  spring: { law: cubic_linear, k1: 4, k2: 2, dl_c: 1.5 }
  damping: { b0: 0.5, b1: 0.1 }
  volume: { form: gradient, k3: 0.075 }
constraints:
  length: { tau0: 0.2 }
  bending: { delta0_deg: 30, mode: world }
  iterations: 50
solver: { dt: 0.1, substeps: 1, integrator: symplectic_euler }
tools:
  - name: probe
    shape: { ball: { radius: 8 } }
    contact: { margin: 1 }
    pose_timeout: 0.5
