# The seed's worked parameters on a generated organ-like model of the seed's size.
#
# Units. The seed prints masses in g, lengths in mm, times in s and forces in "N".
# Read literally in SI (k1 = 4 N/mm = 4000 N/m, b0 = 0.5 N s/mm = 500 N s/m on 1 g
# nodes), its time step of 0.1 s would be unstable by five orders of magnitude (the
# damping alone needs h < 2 m / c = 4 us). The numbers are self-consistent in the
# g-mm-s system, whose force unit is g mm / s^2 = 1e-6 N: this scene declares that
# system, so every value below is the seed's number and converts to SI as
#   per_node 1 g              = 1e-3 kg
#   k1 4 g/s^2 (force/mm)     = 4e-3 N/m
#   k2 2 g/(mm^2 s^2)         = 2e3 N/m^3
#   dl_c 1.5 mm               = 1.5e-3 m
#   b0 0.5 g/s                = 5e-4 N s/m
#   b1 0.1 g/mm               = 0.1 kg/m (N s^2/m^2)
#   k3 0.075 g/(mm^4 s^2)     = 7.5e7 N/m^5 (gradient form, see below)
#   dt 0.1 s                  = 0.1 s
#   loads 2 (force)           = 2e-6 N per node
#
# Volume spring. The seed's k3 = 1 is a coefficient of its centroid form (force
# k3 |dV| on each node). That form is not conservative and, on this model, unstable
# on its own: a pull of 1e-10 N grows into 1.3 % strain, and at the seed's k3 it
# inverts hundreds of tetrahedra (try `volume: { form: seed_centroid, k3: 1 }`).
# The default gradient form gets the same per-node force magnitude at the mean face
# when k3_gradient = k3_seed / |dV/dx| = 1 / 13.3 mm^2 = 0.075 force/mm^5.
#
# Time step. At the seed's dt = 0.1 s the explicit part alone is unstable on this
# mesh (with the constraints off it diverges within 1000 steps; at dt = 0.01 it does
# not). With the length and bending constraints on, every spring stays within 20 %
# and 30 degrees and the run stays finite and bounded, but it never quite comes to
# rest: 40 s after the load is released the kinetic energy is still about 4e-6 J
# (vs 1e-7 J at dt = 0.01 without constraints). That is the seed's "unconditionally
# stable" claim as measured here: bounded, not settled.
name: seed_example
description: >
  The seed's nonlinear springs, damping, virtual body springs and position
  constraints, with its constants, on a 512-node, 2058-tet blob fixed at its base
  and pulled upward at its top until the length constraint engages.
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
loads:
  - nodes: { box: { min: [-100, -100, 8], max: [100, 100, 100] } }
    force: [0, 0, 2]
    ramp: 5
    until: 60
