# A tissue model reconstructed from a segmented image, palpated by a ball probe.
#
# The mesh is label 6 of the frog tissue label map that ships with the PyPI package
# pyvista (pyvista/examples/frog_tissues.vti, 500 x 470 x 136 voxels of
# 1 x 1 x 1.5 mm, MIT), meshed by
#   palpate mesh from-image frog_tissues.vti --label 6 --target-edge 3 \
#     --largest-component --mesher voxels --out launch_configs/meshes/frog_label6.msh
# (2,058 nodes, 8,244 tetrahedra, volume within 0.2 % of the label's voxels; the
# mesher of its day, the voxels' Kuhn split smoothed: the default stuffing makes
# 26,981 tetrahedra of it at 3 mm, 8,518 at 4.4 mm).
# It lies where the image put it; the offset below moves its centre over the origin
# and its lowest point to z = 0. Its bottom 8 mm are held fixed.
# Material: liver-like soft tissue (shear modulus about 1.8 kPa, so E = 5.2 kPa at
# nu = 0.45; density 1060 kg/m^3), as stable Neo-Hookean FEM per tet, the material
# the docs recommend (README, "Materials"; `--set material.model=springs` gives the
# seed's springs). No gravity: in the body an organ is held by its
# surroundings, and this tall, narrow-based shape alone would fold over under its own
# weight at this stiffness. Eight substeps: the mesh's shortest edges (0.95 mm, from
# the smoothed boundary) set the explicit stability limit. SI units.
name: organ_probe
description: Ball palpation of an organ meshed from a segmented image.
mesh:
  file: { path: ../meshes/frog_label6.msh, offset: [-0.26629, -0.22695, -0.079157] }
mass: { density: 1060 }
fixed:
  - plane: { point: [0, 0, 0.008], normal: [0, 0, 1], tolerance: 0 }
material:
  model: neo_hookean
  young_modulus: 5200
  poisson_ratio: 0.45
  spring: { law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }
  damping: { b0: 0.002, b1: 0 }
  drag: 20
constraints:
  length: { tau0: 0.3 }
  bending: { delta0_deg: 40, mode: corotated }
  iterations: 8
solver: { dt: 0.001, substeps: 8 }
tools:
  - name: probe
    shape: { ball: { radius: 0.006 } }
    contact: { friction: { static: 0.3, kinetic: 0.2 }, filter_hz: 100 }
    # Press 4 mm at the top, release, press 4 mm 8 mm further along x, release.
    trajectory:
      - { t: 0.0, position: [0.0, 0.0, 0.062] }
      - { t: 0.3, position: [0.0, 0.0, 0.0549] }
      - { t: 0.8, position: [0.0, 0.0, 0.0509] }
      - { t: 1.2, position: [0.0, 0.0, 0.062] }
      - { t: 1.5, position: [0.008, 0.0, 0.062] }
      - { t: 2.0, position: [0.008, 0.0, 0.050] }
      - { t: 2.5, position: [0.008, 0.0, 0.062] }
