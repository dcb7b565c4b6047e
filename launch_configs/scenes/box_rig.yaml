# A soft block (40 x 40 x 20 mm, E = 5 kPa, nu = 0.45) fixed at its bottom, with a
# ball probe (radius 8 mm) driven by a haptic rig or robot over ROS 2: poses on
# <namespace>/tool/probe/pose, wrenches back on <namespace>/tool/probe/wrench.
# 4 mm cells (3,000 tetrahedra) so that a step fits well inside 1 ms. SI units.
# Material: stable Neo-Hookean FEM per tet, the material the docs recommend for 1 kHz
# (README, "Materials"); `--set material.model=springs` gives the seed's springs (the
# `spring` key, unused by the FEM model).
name: box_rig
description: A soft block and a ball probe streamed over ROS 2.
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
    # No trajectory: poses come from the topic; retracted after 0.5 s without one.
    pose_timeout: 0.5
    # Virtual coupling (on by default for a streamed tool; written out here): the
    # simulated probe, 20 g, follows the device through a spring-damper whose gains
    # come from the device's limits (a desktop device of the Geomagic Touch's class:
    # 1 N/mm stable at its 1 kHz servo rate, 3.3 N, no torque). The device is sent
    # the coupling's force. `enabled: false` gives direct rendering (the device's
    # pose moves the probe, the device feels the tissue's force).
    coupling:
      enabled: true
      mass: 0.02
      device: { max_stiffness: 1000, max_force: 3.3 }
