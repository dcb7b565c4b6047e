"""`palpate mcap export` as ParaView and pandas users open it (issue 16, item 4), in `.ci/run`.

`palpate simulate --scene box_demo --record` (stable Neo-Hookean, a scripted ball
pressing) is exported with `--vtu` and `--csv`, then read back:

1. `session.pvd` parses as XML and lists one frame per recorded mesh state, in
   order of simulated time, each file present;
2. `meshio` (from PyPI, an independent VTU reader) reads every frame: the tetrahedra
   and nodes of the mesh; points minus `displacement` are the rest positions, and the
   points are the recorded mesh state of that tick; `velocity` is zero on the fixed
   base, and every frame (velocity and stress too) equals the one `simulate
   --vtu-every` writes at that tick in a direct run; `stress` is a
   symmetric 3 x 3 tensor per tetrahedron whose von Mises value is `von_mises`, and
   the most stressed tetrahedron lies under the ball;
3. Palpate's own reader (`palpate mesh info --json`) reads a frame;
4. the CSV files parse strictly and hold exactly the recorded wrenches and contacts
   (and, given a serve recording as argv[1], its loop events);
5. bad input is refused with a message, not a panic.

Prints "export: N passed, M failed".
"""
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

import meshio
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
TMP = tempfile.mkdtemp()
failures, passed = [], []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    (passed if ok else failures).append(what)


def palpate(*args):
    return subprocess.run([BIN, *args], capture_output=True, text=True, timeout=600, cwd=ROOT)


def decoded(path, topics):
    out = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _s, ch, m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=topics):
            out[ch.topic].append((m, msg))
    return out


def strict_rows(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f, strict=True))
    header, body = rows[0], rows[1:]
    assert all(len(r) == len(header) for r in body), f"{path}: a row with another number of fields"
    return header, body


rec = os.path.join(TMP, "demo.mcap")
r = palpate("simulate", "--scene", "launch_configs/scenes/box_demo.yaml", "--steps", "600", "--record", rec)
if r.returncode != 0:
    sys.exit("export: simulate --record failed: " + r.stderr)
vtu, csvd = os.path.join(TMP, "vtu"), os.path.join(TMP, "csv")
r = palpate("mcap", "export", rec, "--vtu", vtu, "--csv", csvd)
rep = json.loads(r.stdout) if r.returncode == 0 else {}
check(r.returncode == 0 and rep.get("stress") is True, f"mcap export --vtu --csv: {rep.get('frames')} frames, stress {rep.get('stress')} {r.stderr.strip()[-300:]}")

rd = decoded(rec, ["/palpate/mesh/state", "/palpate/mesh/topology", "/palpate/tool/probe/wrench", "/palpate/contacts"])
states = {m.sequence: msg for m, msg in rd["/palpate/mesh/state"]}
topo = rd["/palpate/mesh/topology"][0][1]
rest = np.array(topo.rest_positions, dtype=float).reshape(-1, 3)
tets = np.array(topo.tetrahedra).reshape(-1, 4)

# 1. The collection.
pvd = ET.parse(os.path.join(vtu, "session.pvd")).getroot()
ds = pvd.findall("./Collection/DataSet")
times = [float(d.get("timestep")) for d in ds]
files = [os.path.join(vtu, d.get("file")) for d in ds]
check(pvd.get("type") == "Collection" and len(ds) == len(states) and times == sorted(times) and all(os.path.exists(f) for f in files), f"session.pvd: {len(ds)} frames for {len(states)} recorded mesh states, in time order, every file present")

# 2. meshio.
pos_err, rest_err, sym_err, vm_err, shapes_ok = 0.0, 0.0, 0.0, 0.0, True
vel_rel = []
for d, path in zip(ds, files):
    m = meshio.read(path)
    tick = int(os.path.basename(path)[6:-4])
    tet = m.cells_dict.get("tetra")
    shapes_ok &= tet is not None and (tet == tets).all() and m.points.shape == rest.shape
    if not shapes_ok:
        break
    disp, vel = m.point_data["displacement"], m.point_data["velocity"]
    rest_err = max(rest_err, np.abs(m.points - disp - rest).max())
    recorded = np.array(states[tick].positions, dtype=float).reshape(-1, 3)
    pos_err = max(pos_err, np.abs(m.points - recorded).max())
    still = np.abs(disp).max(axis=1) == 0.0
    fixed_ok = still.any() and np.abs(vel[still]).max() == 0.0
    vel_rel.append((fixed_ok, np.abs(vel).max()))
    s = np.asarray(m.cell_data["stress"][0]).reshape(-1, 3, 3)
    vm = np.asarray(m.cell_data["von_mises"][0]).reshape(-1)
    smax = np.abs(s).max()
    sym_err = max(sym_err, np.abs(s - s.transpose(0, 2, 1)).max() / max(smax, 1e-30))
    dev = 0.5 * (s + s.transpose(0, 2, 1))
    dev = dev - np.eye(3) * (np.trace(dev, axis1=1, axis2=2) / 3.0)[:, None, None]
    vm2 = np.sqrt(1.5 * (dev ** 2).sum(axis=(1, 2)))
    vm_err = max(vm_err, np.abs(vm2 - vm).max() / max(vm.max(), 1e-30))
check(shapes_ok, f"meshio reads every frame: {len(tets)} tetrahedra, {len(rest)} nodes, as the recorded topology")
check(rest_err < 1e-6 and pos_err < 1e-6, f"points are the recorded mesh state ({pos_err:.1e} m, float32), points minus displacement the rest positions ({rest_err:.1e} m)")
# The same run straight from simulate --vtu-every at the recorded mesh ticks: the
# export's replay must give the very same frames (velocity and stress included).
every = int(os.path.basename(files[0])[6:-4])
direct = os.path.join(TMP, "direct")
r = palpate("simulate", "--scene", "launch_configs/scenes/box_demo.yaml", "--steps", "600", "--vtu-every", str(every), "--out", direct)
same = r.returncode == 0
for path in files:
    a, b = meshio.read(path), meshio.read(os.path.join(direct, os.path.basename(path)))
    same &= all(np.array_equal(a.point_data[k], b.point_data[k]) for k in ("displacement", "velocity"))
    same &= all(np.array_equal(a.cell_data[k][0], b.cell_data[k][0]) for k in ("stress", "von_mises"))
fixed_ok = all(f for f, _ in vel_rel)
vmax = max(v for _, v in vel_rel)
check(same and fixed_ok and vmax > 1e-3, f"velocity: zero on the fixed base, up to {vmax:.3f} m/s; every exported frame equals the one `simulate --vtu-every {every}` writes at that tick, velocity and stress included")
check(sym_err < 1e-6 and vm_err < 1e-9, f"stress: symmetric Cauchy tensors (asymmetry {sym_err:.1e} of the largest), von_mises their von Mises stress ({vm_err:.1e})")
# The most stressed tetrahedron lies under the ball (the last frame: pressing).
last = meshio.read(files[-1])
vm = np.asarray(last.cell_data["von_mises"][0]).reshape(-1)
centroid = last.points[tets].mean(axis=1)
wr = rd["/palpate/contacts"][-1][1].tools[0]
ball = None
tf = decoded(rec, ["/tf"])["/tf"]
if tf:
    tr = tf[-1][1].transforms[0].transform.translation
    ball = np.array([tr.x, tr.y, tr.z])
if ball is not None and wr.contact_points > 0:
    dist = np.linalg.norm(centroid - ball, axis=1)
    rank = (dist < dist[int(np.argmax(vm))]).mean()
    check(rank < 0.1, f"the largest von Mises stress ({vm.max():.0f} Pa) is under the ball (nearer than {100 * (1 - rank):.0f} % of the tetrahedra)")
else:
    check(False, "the last frame has the ball in contact (to locate the stress)")

# 3. Palpate's own reader.
info = palpate("mesh", "info", files[-1], "--json")
mi = json.loads(info.stdout) if info.returncode == 0 else {}
check(mi.get("nodes") == len(rest) and mi.get("tets") == len(tets), f"palpate mesh info reads a frame ({mi.get('nodes')} nodes, {mi.get('tets')} tets)")

# 4. CSV.
h, rows = strict_rows(os.path.join(csvd, "wrenches.csv"))
rec_fz = [msg.wrench.force.z for _m, msg in rd["/palpate/tool/probe/wrench"]]
fz = [float(r[h.index("fz")]) for r in rows if r[h.index("tool")] == "probe"]
check(h[:4] == ["tick", "log_time_ns", "stamp_s", "tool"] and fz == rec_fz, f"wrenches.csv parses strictly and holds the {len(rec_fz)} recorded wrenches, bit for bit")
h, rows = strict_rows(os.path.join(csvd, "contacts.csv"))
rec_c = [(msg.tick, t.contact_points, t.force.z) for _m, msg in rd["/palpate/contacts"] for t in msg.tools]
got = [(int(r[0]), int(r[h.index("contact_points")]), float(r[h.index("fz")])) for r in rows]
check(got == rec_c, f"contacts.csv holds the {len(rec_c)} recorded tool contacts")
h, rows = strict_rows(os.path.join(csvd, "events.csv"))
check(h[:3] == ["tick", "log_time_ns", "kind"] and rows == [], "events.csv: a headless run has no loop events, and says so with its header alone")
if len(sys.argv) > 1:
    serve_rec = sys.argv[1]
    out = os.path.join(TMP, "serve_csv")
    r = palpate("mcap", "export", serve_rec, "--csv", out)
    ev = decoded(serve_rec, ["/palpate/loop/events"])["/palpate/loop/events"]
    h, rows = strict_rows(os.path.join(out, "events.csv")) if r.returncode == 0 else ([], [])
    kinds = {r[2] for r in rows}
    check(r.returncode == 0 and len(rows) == len(ev) and kinds >= {"pose", "retract", "reset", "pause", "resume"}, f"a served session's events.csv holds its {len(ev)} loop events, every kind ({sorted(kinds)})")

# 5. Bad input.
r1 = palpate("mcap", "export", rec)
junk = os.path.join(TMP, "junk.mcap")
open(junk, "wb").write(b"not an mcap file at all")
r2 = palpate("mcap", "export", junk, "--csv", os.path.join(TMP, "j"))
ok = r1.returncode == 1 and "nothing to export" in r1.stderr and r2.returncode == 1 and "junk.mcap" in r2.stderr and "panicked" not in r1.stderr + r2.stderr
check(ok, f"bad input refused: '{r1.stderr.strip()[:120]}'; '{r2.stderr.strip()[:120]}'")

print(f"export: {len(passed)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
