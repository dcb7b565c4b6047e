"""Region tags as meshio (an independent reader of Gmsh and VTK files) sees them, in
`.ci/run` (issue 13, item 4).

`palpate mesh from-image` meshes the bundled two-label map
(`launch_configs/meshes/liver_inclusion_label.nrrd`, labels 1 and 2) to `.msh`
(ASCII and binary, through `mesh convert --binary`) and `.vtu`; meshio reads each:

1. the tetrahedra and nodes Palpate wrote, every tetrahedron tagged: the physical
   group (`gmsh:physical`) or the `region` cell array, 1 or 2, with as many of each
   as `palpate mesh info --json` reports per region;
2. the Gmsh physical groups are named `region_1` and `region_2` (`field_data`);
3. the interface is conforming, counted by this script on the cells meshio read:
   no face has more than two tetrahedra, and the faces with one tetrahedron of each
   region (the interface) are as many as Palpate reports for each region;
4. `mesh convert` of the `.vtu` back to `.msh` keeps the tags.

Prints "regions: N passed, M failed".
"""
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter

import meshio
import numpy as np

import palpate_bin

ROOT = palpate_bin.ROOT
BIN = palpate_bin.find()
passed, failed = 0, 0


def check(ok, what):
    global passed, failed
    if ok:
        passed += 1
    else:
        failed += 1
        print("FAIL:", what)


def run(*args):
    r = subprocess.run([BIN, *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"palpate {' '.join(args)} failed: {r.stderr}")
    return r.stdout


def tags_of(mesh, name):
    """The tetrahedra and their tags from meshio's cell blocks and cell data."""
    tets, tags = [], []
    for k, block in enumerate(mesh.cells):
        if block.type != "tetra":
            continue
        tets.append(block.data)
        tags.append(np.asarray(mesh.cell_data[name][k]).astype(int).ravel())
    return np.vstack(tets), np.concatenate(tags)


def interface_faces(tets, tags):
    count, owner = Counter(), {}
    for t, r in zip(tets, tags):
        for f in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
            key = tuple(sorted(int(t[i]) for i in f))
            count[key] += 1
            owner.setdefault(key, []).append(int(r))
    return max(count.values()), sum(1 for k, c in count.items() if c == 2 and len(set(owner[k])) == 2)


with tempfile.TemporaryDirectory() as d:
    image = os.path.join(ROOT, "launch_configs", "meshes", "liver_inclusion_label.nrrd")
    msh, vtu, binary, back = (os.path.join(d, n) for n in ("m.msh", "m.vtu", "b.msh", "back.msh"))
    run("mesh", "from-image", image, "--label", "1,2", "--target-edge", "4", "--out", msh)
    run("mesh", "from-image", image, "--label", "1,2", "--target-edge", "4", "--out", vtu)
    run("mesh", "convert", msh, binary, "--binary")
    run("mesh", "convert", vtu, back)
    info = json.loads(run("mesh", "info", msh, "--json"))
    regions = {r["tag"]: r for r in info["regions"]}
    check(sorted(regions) == [1, 2], f"palpate's regions {sorted(regions)}")
    for path, name in ((msh, "gmsh:physical"), (binary, "gmsh:physical"), (vtu, "region"), (back, "gmsh:physical")):
        m = meshio.read(path)
        tets, tags = tags_of(m, name)
        label = os.path.basename(path)
        check(len(tets) == info["tets"] and len(m.points) == info["nodes"], f"{label}: {len(tets)} tets, {len(m.points)} nodes")
        c = Counter(tags.tolist())
        check(set(c) == {1, 2}, f"{label}: tags {sorted(c)}")
        for tag, r in regions.items():
            check(c[tag] == r["tets"], f"{label}: region {tag} has {c[tag]} tets, palpate says {r['tets']}")
        most, iface = interface_faces(tets, tags)
        check(most <= 2, f"{label}: a face has {most} tetrahedra")
        check(iface > 0 and all(iface == r["interface_triangles"] for r in regions.values()), f"{label}: {iface} interface faces")
        if name == "gmsh:physical":
            names = {k: v[0] for k, v in m.field_data.items()}
            check(names.get("region_1") == 1 and names.get("region_2") == 2, f"{label}: physical names {m.field_data}")

print(f"regions: {passed} passed, {failed} failed")
sys.exit(1 if failed else 0)
