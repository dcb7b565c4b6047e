# Palpating for a tumour: a ball probe sweeps, pressed 3 mm in, across a slab of soft
# tissue that hides a stiffer inclusion, as a surgeon's finger or a robot's probe
# finds a tumour in a liver lobe. Two regions of one mesh, each its own material.
#
# The mesh is the synthetic label map `liver_inclusion_label.nrrd` (made by
# `liver_inclusion.py` beside it: a rounded 80 x 50 x 25 mm slab, label 1, with a
# ball of radius 7 mm, label 2, centred at (10, 0, 14) mm, its top 4 mm under the
# surface), meshed as two regions sharing a conforming interface:
#   palpate mesh from-image launch_configs/meshes/liver_inclusion_label.nrrd \
#     --label 1,2 --target-edge 4 --surface-tolerance off \
#     --out launch_configs/meshes/liver_inclusion.msh
# (4,273 nodes, 19,950 tetrahedra; each region's volume within 0.05 % of its voxels;
# the lattice alone, within 1.51 voxels of the label: its regular tetrahedra, dihedral
# angles of at least 19.6 degrees, are what the substeps below were chosen for).
# Every tetrahedron carries its label as its region (a Gmsh physical group), which
# `material.regions` below refers to.
# Material: liver-like tissue (E = 5 kPa, nu = 0.45, 1060 kg/m^3) and a tumour ten
# times stiffer (50 kPa, 1100 kg/m^3), stable Neo-Hookean FEM per tet. Eight
# substeps: the stiff inclusion's waves and the mesh's shortest edges (0.95 mm) set
# the explicit limit. The bottom 2 mm are held; no gravity (the body holds the organ).
# The probe's force (the `probe` wrench) rises as it passes over the inclusion:
# `tests/regions.rs` checks it against the same sweep with the inclusion as soft as
# the rest. SI units.
name: liver_inclusion
description: A probe sweeps over a soft slab with a stiffer inclusion (a tumour in a liver lobe).
mesh:
  file: { path: ../meshes/liver_inclusion.msh }
mass: { density: 1060 }
fixed:
  - plane: { point: [0, 0, 0.002], normal: [0, 0, 1], tolerance: 0 }
material:
  model: neo_hookean
  young_modulus: 5000
  poisson_ratio: 0.45
  damping: { b0: 0.002, b1: 0 }
  drag: 20
  regions:
    2: { young_modulus: 50000, density: 1100 }
constraints:
  length: { tau0: 0.3 }
  iterations: 2
solver: { dt: 0.001, substeps: 8 }
tools:
  - name: probe
    shape: { ball: { radius: 0.005 } }
    contact: { compliance: 0, margin: 0.001 }
    # Press 3 mm in at x = -25 mm, sweep to x = +30 mm at 20 mm/s, lift.
    trajectory:
      - { t: 0.0, position: [-0.025, 0.0, 0.031] }
      - { t: 0.3, position: [-0.025, 0.0, 0.027] }
      - { t: 3.05, position: [0.030, 0.0, 0.027] }
      - { t: 3.3, position: [0.030, 0.0, 0.031] }
