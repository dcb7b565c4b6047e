"""Recorded viewer topics as viewers read them (issue 16, item 1), in `.ci/run`.

`palpate simulate --scene box_indent --record` writes a session in which a ball
presses a block. Two independent readers (Python `mcap` with `mcap-ros2-support`, and
`rosbags`) decode the viewer topics, and their content is checked against the
mesh state recorded at the same tick:

1. `/palpate/mesh/marker` (`visualization_msgs/msg/Marker`, the type Foxglove's 3D
   panel and RViz draw): a TRIANGLE_LIST whose corners are the recorded node
   positions of the surface triangles (from `mesh/topology`), one colour per corner,
   the rest colour where the node has not moved and another where it moved most;
2. `/palpate/tools/markers` (`MarkerArray`): the ball's triangles at its pose, the
   points where the surface touches it, and a force arrow equal to 0.05 m/N times the recorded
   contact force;
3. `/tf` (`tf2_msgs/msg/TFMessage`): the tool frame in `world`, at the marker's pose;
4. one of each per mesh state, same ticks; both readers agree;
5. `--no-viewer-topics` leaves the three out; `replay --verify` compares them.

Prints "viewer: N passed, M failed".
"""
import json
import math
import os
import subprocess
import sys
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
TMP = tempfile.mkdtemp()
SCENE = os.path.join(ROOT, "launch_configs", "scenes", "box_indent.yaml")
VIEWER = {
    "/palpate/mesh/marker": "visualization_msgs/msg/Marker",
    "/palpate/tools/markers": "visualization_msgs/msg/MarkerArray",
    "/tf": "tf2_msgs/msg/TFMessage",
}
# Foxglove's 3D panel draws these schema names (its documented ROS 2 support:
# visualization_msgs/msg/Marker and MarkerArray, tf2_msgs/msg/TFMessage on /tf).
REST = (0.267, 0.005, 0.329)

failures, passed = [], []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    (passed if ok else failures).append(what)


def palpate(*args):
    return subprocess.run([BIN, *args], capture_output=True, text=True, timeout=600, cwd=ROOT)


rec = os.path.join(TMP, "indent.mcap")
r = palpate("simulate", "--scene", SCENE, "--steps", "1500", "--record", rec)
if r.returncode != 0:
    print(r.stderr)
    sys.exit("viewer: palpate simulate --record failed")

# Python mcap + mcap-ros2-support: every message by topic and tick (the sequence).
by = defaultdict(dict)
schemas = {}
with open(rec, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    profile = reader.get_header().profile
    for schema, channel, message, msg in reader.iter_decoded_messages():
        schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
        by[channel.topic][message.sequence] = msg
check(profile == "ros2" and all(schemas.get(t) == (ty, "ros2msg", "cdr") for t, ty in VIEWER.items()), f"profile ros2; the viewer topics have the schemas Foxglove draws ({ {t: schemas.get(t) for t in VIEWER} })")
ticks = sorted(by["/palpate/mesh/state"])
check(len(ticks) > 10 and all(sorted(by[t]) == ticks for t in VIEWER), f"one marker, marker array and /tf per mesh state ({len(ticks)}), at the same ticks")

topo = next(iter(by["/palpate/mesh/topology"].values()))
tri = list(topo.surface_triangles)
rest = topo.rest_positions


def node(pos, i):
    return (pos[3 * i], pos[3 * i + 1], pos[3 * i + 2])


# 1. The surface marker against the mesh state of its tick.
worst, colour_ok, moved_ok = 0.0, True, True
for t in ticks:
    m, s = by["/palpate/mesh/marker"][t], by["/palpate/mesh/state"][t]
    if m.type != 11 or m.header.frame_id != "world" or len(m.points) != len(tri) or len(m.colors) != len(tri):
        worst = math.inf
        break
    disp = {}
    for p, c, n in zip(m.points, m.colors, tri):
        q = node(s.positions, n)
        worst = max(worst, abs(p.x - q[0]), abs(p.y - q[1]), abs(p.z - q[2]))
        disp[n] = (math.dist(q, node(rest, n)), (c.r, c.g, c.b))
    still = [c for d, c in disp.values() if d < 1e-12]
    colour_ok &= bool(still) and all(max(abs(a - b) for a, b in zip(c, REST)) < 1e-6 for c in still)
    if t == ticks[-1]:
        dmax, cmax = max(disp.values())
        moved_ok = dmax > 1e-4 and max(abs(a - b) for a, b in zip(cmax, REST)) > 0.1
check(worst < 1e-6, f"marker corners are the recorded surface node positions (largest difference {worst:.2e} m, float32 mesh state)")
check(colour_ok and moved_ok, "marker colours: the rest colour where nodes have not moved (the fixed base), another where the ball pressed most")

# 2. and 3. Tools, contacts, forces and /tf.
arrow_err, pose_err, touched, shape_ok = 0.0, 0.0, 0, True
for t in ticks:
    ma = {(m.ns, m.id): m for m in by["/palpate/tools/markers"][t].markers}
    tf = {x.child_frame_id: x for x in by["/tf"][t].transforms}
    c = by["/palpate/contacts"][t].tools[0]
    shape, arrow, pts = ma.get(("tools", 0)), ma.get(("forces", 0)), ma.get(("contacts", 0))
    if shape is None or arrow is None or pts is None or "probe" not in tf:
        shape_ok = False
        break
    x = tf["probe"]
    shape_ok &= shape.type == 11 and len(shape.points) > 100 and x.header.frame_id == "world"
    tr, p = x.transform.translation, shape.pose.position
    pose_err = max(pose_err, abs(tr.x - p.x), abs(tr.y - p.y), abs(tr.z - p.z))
    # Ball radius 8 mm: every triangle corner 8 mm from the tool origin.
    shape_ok &= all(abs(math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z) - 0.008) < 1e-9 for q in shape.points)
    f = (c.force.x, c.force.y, c.force.z)
    if math.hypot(*f) > 0:
        a, b = arrow.points
        d = (b.x - a.x, b.y - a.y, b.z - a.z)
        arrow_err = max(arrow_err, max(abs(d[i] - 0.05 * f[i]) for i in range(3)), abs(a.x - tr.x) + abs(a.z - tr.z))
        touched = max(touched, len(pts.points))
        shape_ok &= all(abs(math.dist((q.x, q.y, q.z), (tr.x, tr.y, tr.z)) - 0.008) < 2e-4 for q in pts.points)
    else:
        shape_ok &= arrow.action == 2
last = by["/palpate/contacts"][ticks[-1]].tools[0]
check(shape_ok and pose_err < 1e-12, f"tool marker: the ball's triangles (radius 8 mm) at the /tf pose of 'probe' in 'world' (largest difference {pose_err:.1e} m)")
check(last.force.z > 0.05 and arrow_err < 1e-12, f"force arrow from the tool's origin, 0.05 m/N times the recorded contact force (last fz {last.force.z:.4f} N, largest difference {arrow_err:.1e} m)")
check(touched > 3, f"contact points: up to {touched} points where surface triangles touch the ball")

# 4. rosbags agrees.
rb = Counter()
rb_tris, rb_tf = 0, None
with AnyReader([Path(rec)]) as reader:
    for conn, _t, raw in reader.messages():
        msg = reader.deserialize(raw, conn.msgtype)
        rb[conn.topic] += 1
        if conn.topic == "/palpate/mesh/marker":
            rb_tris = len(msg.points)
        if conn.topic == "/tf":
            rb_tf = msg.transforms[0].transform.translation
mc = {t: len(v) for t, v in by.items()}
last_tf = by["/tf"][ticks[-1]].transforms[0].transform.translation
check(all(rb[t] == mc[t] for t in VIEWER) and rb_tris == len(tri) and rb_tf is not None and abs(rb_tf.z - last_tf.z) < 1e-15, f"rosbags decodes the viewer topics alike ({ {t: rb[t] for t in VIEWER} })")

# 5. Leaving them out, and verifying them.
lean = os.path.join(TMP, "lean.mcap")
r = palpate("simulate", "--scene", SCENE, "--steps", "1500", "--record", lean, "--no-viewer-topics")
with open(lean, "rb") as f:
    topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
check(r.returncode == 0 and not (topics & set(VIEWER)) and "/palpate/mesh/state" in topics, "--no-viewer-topics leaves the three out, the rest stays")
v = palpate("replay", rec, "--verify")
rep = json.loads(v.stdout) if v.returncode == 0 else {}
cmp = rep.get("compared_by_topic", {})
check(v.returncode == 0 and all(cmp.get(t) == len(ticks) for t in VIEWER), f"replay --verify compares the viewer topics too ({ {t: cmp.get(t) for t in VIEWER} })")
size = os.path.getsize(rec) / 1e6
lean_size = os.path.getsize(lean) / 1e6
print(f"viewer: box_indent, 1.5 s simulated ({len(ticks)} mesh states): {size:.2f} MB recorded, {lean_size:.2f} MB without the viewer topics", flush=True)

print(f"viewer: {len(passed)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
