"""Writes `liver_inclusion_label.nrrd`, the synthetic label map of the bundled scene
`liver_inclusion.yaml`: a slab of soft tissue (label 1) with a stiffer spherical
inclusion (label 2, as a tumour in a liver lobe), 1 mm voxels.

- tissue: |x / 40|^4 + |y / 25|^4 <= 1 (a rounded 80 x 50 mm footprint), 0 <= z <= 25 mm;
- inclusion: a ball of radius 7 mm centred at (10, 0, 14) mm (its top 4 mm under
  the tissue's flat top).

The voxel centres are at (i + 0.5) mm from the image origin (-45, -30, -2) mm.
Needs numpy. Then:

    palpate mesh from-image launch_configs/meshes/liver_inclusion_label.nrrd \
      --label 1,2 --target-edge 4 --surface-tolerance off \
      --out launch_configs/meshes/liver_inclusion.msh
"""
import gzip
import os

import numpy as np

origin = np.array([-45.0, -30.0, -2.0])
shape = (90, 60, 30)  # x, y, z voxels of 1 mm
i, j, k = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
x, y, z = (origin[0] + i + 0.5, origin[1] + j + 0.5, origin[2] + k + 0.5)
labels = np.zeros(shape, dtype=np.uint8)
tissue = (np.abs(x / 40.0) ** 4 + np.abs(y / 25.0) ** 4 <= 1.0) & (z >= 0) & (z <= 25)
labels[tissue] = 1
labels[(x - 10) ** 2 + y**2 + (z - 14) ** 2 <= 7.0**2] = 2
header = (
    "NRRD0004\n"
    "# Palpate: launch_configs/meshes/liver_inclusion.py\n"
    "type: uint8\n"
    "dimension: 3\n"
    "space: left-posterior-superior\n"
    f"sizes: {shape[0]} {shape[1]} {shape[2]}\n"
    "space directions: (1,0,0) (0,1,0) (0,0,1)\n"
    "kinds: domain domain domain\n"
    "endian: little\n"
    "encoding: gzip\n"
    f"space origin: ({origin[0] + 0.5},{origin[1] + 0.5},{origin[2] + 0.5})\n"
    "space units: \"mm\" \"mm\" \"mm\"\n"
    "\n"
)
out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "liver_inclusion_label.nrrd")
with open(out, "wb") as f:
    f.write(header.encode())
    # NRRD's fastest axis is the first size (x): Fortran order.
    f.write(gzip.compress(labels.tobytes(order="F"), mtime=0))
print(out, labels.shape, {int(v): int((labels == v).sum()) for v in np.unique(labels)})
