"""End-to-end test of `palpate serve` over DDS with an independent client (Cyclone DDS,
the DDS rclpy runs on). Loopback only; run it inside `unshare -n` (see .ci/run).

It starts the server on the box_rig scene, then as a haptic rig would: publishes
poses at 1 kHz that press the ball into the block and reads the wrenches back.
Checks: the force appears, opposes the press and grows with depth; each wrench
carries the stamp of a pose that was sent; a reliable and a best-effort publisher
both reach the node; NaN and non-unit-quaternion poses are dropped and counted while
the server keeps publishing; the other topics decode and a late joiner gets the
topology; the `pause` and `reset` services act and answer; a publisher that stops
gets its tool retracted. Prints
the pose-to-wrench round trip (median, p99) and the server's loop statistics.
"""
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import ros_types as rt  # noqa: E402

rt.use_loopback_config()

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
SECONDS = float(os.environ.get("PALPATE_INTEROP_SECONDS", "24"))
stats_path = os.path.join(tempfile.mkdtemp(), "stats.json")
# With PALPATE_RECORD the session is recorded there (tests/interop/recording.py reads it).
RECORD = os.environ.get("PALPATE_RECORD")
server = subprocess.Popen([BIN, "serve", "--scene", os.path.join(ROOT, "launch_configs/scenes/box_rig.yaml"), "--duration", str(SECONDS), "--stats", stats_path] + (["--record", RECORD] if RECORD else []), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

failures = []
passed = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    (passed if ok else failures).append(what)


dp = DomainParticipant(0)
pose_topic = Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped)
wrench_topic = Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped)
best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
reliable = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10))
writer_be = DataWriter(dp, pose_topic, qos=best_effort)
writer_rel = DataWriter(dp, pose_topic, qos=reliable)
reader = DataReader(dp, wrench_topic, qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))

# Discovery: wait for the first wrench (the server publishes every tick).
t0 = time.time()
got = []
while time.time() - t0 < 10 and not got:
    got = reader.take(N=100)
    time.sleep(0.01)
check(bool(got), "the server's wrenches reach the client (discovery on loopback)")
if not got:
    server.kill()
    print(server.communicate()[1][-3000:])
    sys.exit(1)

TOP, R, X, Y = 0.02, 0.008, 0.02, 0.02
sent = {}  # stamp (sec, nanosec) -> (send time, depth)
recv = []  # (receive time, stamp, fz)


def drain():
    for w in reader.take(N=1000):
        recv.append((time.time(), (w.header.stamp.sec, w.header.stamp.nanosec), w.wrench.force.z))


def publish(writer, depth, t_sim, qx=0.0, qw=1.0, z=None):
    zc = TOP + R - depth if z is None else z
    stamp = rt.Time(sec=int(t_sim), nanosec=int((t_sim % 1) * 1e9))
    msg = rt.PoseStamped(header=rt.Header(stamp=stamp, frame_id="world"), pose=rt.Pose(position=rt.Point(X, Y, zc), orientation=rt.Quaternion(qx, 0.0, 0.0, qw)))
    writer.write(msg)
    sent[(stamp.sec, stamp.nanosec)] = (time.time(), depth)


def run(writer, depth_of, seconds, t_start):
    """Publish at 1 kHz for `seconds`, depth_of(t) the depth at time t."""
    t = 0.0
    start = time.time()
    k = 0
    while t < seconds:
        t = time.time() - start
        publish(writer, depth_of(t), t_start + t)
        drain()
        k += 1
        rt.wait_until(start + k * 1e-3)
    return t_start + seconds


def mean_fz_between(t0, t1):
    v = [fz for (tr, st, fz) in recv if t0 <= tr <= t1]
    return statistics.mean(v) if v else float("nan")


# 1. Best-effort rig: approach, press to 1 mm, then to 3 mm, hold.
clock = 100.0
ts = time.time()
clock = run(writer_be, lambda t: -0.5e-3 + min(t, 1.0) * 1.5e-3, 1.5, clock)  # to 1 mm
t_1mm = time.time()
clock = run(writer_be, lambda t: 1e-3 + min(t, 1.0) * 2e-3, 2.0, clock)  # to 3 mm
t_3mm = time.time()
f1 = mean_fz_between(t_1mm - 0.3, t_1mm)
f3 = mean_fz_between(t_3mm - 0.3, t_3mm)
check(f3 > 0.02, f"the force appears and opposes the press (fz = {f3:.4f} N at 3 mm, upward)")
check(f3 > f1 > 0.0, f"the force grows with depth ({f1:.4f} N at 1 mm < {f3:.4f} N at 3 mm)")
stamped = [r for r in recv if r[0] >= ts and r[1] in sent]
check(len(stamped) > 0.9 * len([r for r in recv if r[0] >= ts]), "every wrench carries the stamp of a pose that was sent")
lat = sorted((tr - sent[st][0]) * 1e3 for (tr, st, fz) in stamped)
if lat:
    print(f"pose-to-wrench round trip over {len(lat)} samples: median {lat[len(lat) // 2]:.3f} ms, p99 {lat[int(0.99 * (len(lat) - 1))]:.3f} ms", flush=True)

# 2. A reliable publisher reaches the node too: lift to 1 mm with it alone.
clock = run(writer_rel, lambda t: 1e-3, 1.5, clock)
f_rel = mean_fz_between(time.time() - 0.3, time.time())
check(0.0 < f_rel < 0.8 * f3, f"a reliable publisher reaches the node (fz {f_rel:.4f} N at 1 mm)")

# 3. Bad poses: NaN, infinite, non-unit quaternion; the server keeps publishing.
n_before = len(recv)
for k in range(200):
    if k % 3 == 0:
        publish(writer_be, float("nan"), clock + k * 1e-3)
    elif k % 3 == 1:
        publish(writer_be, 0.0, clock + k * 1e-3, qx=0.5, qw=1.0)
    else:
        publish(writer_be, 0.0, clock + k * 1e-3, z=float("inf"))
    drain()
    time.sleep(1e-3)
clock += 0.2
time.sleep(0.1)
drain()
check(len(recv) > n_before + 50, "the server keeps publishing while it drops bad poses")

# 3b. Samples that do not decode as a PoseStamped, from look-alike types of the same
#     DDS name (a truncated one, and one whose frame_id length runs past the data),
#     each on a participant of its own: counted, never taken, the loop goes on.
from dataclasses import dataclass  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import int32, uint32  # noqa: E402


@dataclass
class ShortPose(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    sec: int32 = 0


@dataclass
class LongString(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    sec: int32 = 0
    nanosec: uint32 = 0
    frame_id_length: uint32 = 0xFFFFFFF0


odd = []
for ty, sample in ((ShortPose, ShortPose(sec=5)), (LongString, LongString(sec=5))):
    pdp = DomainParticipant(0)
    odd.append((pdp, DataWriter(pdp, Topic(pdp, "rt/palpate/tool/probe/pose", ty), qos=best_effort), sample))
time.sleep(1.0)  # discovery of the new writers
n_before = len(recv)
for k in range(100):
    for _, wr, sample in odd:
        wr.write(sample)
    publish(writer_be, 0.0, clock + k * 1e-3)
    drain()
    time.sleep(1e-3)
clock += 0.1
time.sleep(0.1)
drain()
check(len(recv) > n_before + 50, "the server keeps publishing beside samples it cannot decode")

# 4. The other topics: marker, contacts, diagnostics decode; a late joiner (a reader
#    created now, long after the server published it once) gets the topology.
def first(topic_name, ty, qos, seconds=3.0):
    r = DataReader(dp, Topic(dp, topic_name, ty), qos=qos)
    t0 = time.time()
    while time.time() - t0 < seconds:
        got = r.take(N=10)
        if got:
            return got[-1]
        time.sleep(0.01)
    return None


rel_qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(1))
latched = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(1), Policy.Durability.TransientLocal)
topo = first("rt/palpate/mesh/topology", rt.MeshTopology, latched)
check(topo is not None and topo.node_count == 726 and len(topo.tetrahedra) == 4 * 3000 and len(topo.surface_triangles) % 3 == 0 and len(topo.rest_positions) == 3 * 726, "a late joiner gets mesh/topology (726 nodes, 3000 tets)")
marker = first("rt/palpate/mesh/marker", rt.Marker, rel_qos)
check(marker is not None and marker.type == 11 and topo is not None and len(marker.points) == len(topo.surface_triangles), "mesh/marker decodes: a TRIANGLE_LIST of the surface")
# The viewer topics, read while the probe streams (so it is not retracted).
r_tools = DataReader(dp, Topic(dp, "rt/palpate/tools/markers", rt.MarkerArray), qos=rel_qos)
r_tf = DataReader(dp, Topic(dp, "rt/tf", rt.TFMessage), qos=rel_qos)
r_coupling = DataReader(dp, Topic(dp, "rt/palpate/coupling", rt.CouplingState), qos=rel_qos)
clock = run(writer_be, lambda t: 1e-3, 0.5, clock)
tools = (r_tools.take(N=10) or [None])[-1]
shapes = [m for m in (tools.markers if tools else []) if m.ns == "tools" and m.type == 11]
check(bool(shapes) and {m.ns for m in tools.markers} == {"tools", "contacts", "forces"} and all(m.header.frame_id == "world" for m in tools.markers), "tools/markers decodes: the probe's shape (a TRIANGLE_LIST), contacts and force markers in world")
tf = (r_tf.take(N=10) or [None])[-1]
frames = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] if tf else None
check(frames == [("world", "probe"), ("world", "probe_device")], f"/tf decodes: the simulated probe's frame and its device's in world ({frames})")
# The coupling's state: the device where this client put it (1 mm deep, held for
# 0.5 s), the simulated probe held above it by the tissue, the force on the device
# upward, the gains passive; the device's frame on /tf at the device pose.
cs = (r_coupling.take(N=10) or [None])[-1]
cp = cs.tools[0] if cs and cs.tools else None
if cp is not None:
    d, p = cp.device_pose.position, cp.tool_pose.position
    want = (X, Y, TOP + R - 1e-3)
    check(cp.name == "probe" and cp.has_device and (d.x, d.y, d.z) == want, f"coupling decodes: the device at the pose sent ({(d.x, d.y, d.z)} against {want})")
    check(p.z > d.z and abs((p.z - d.z) - cp.offset.z) < 1e-12 and cp.force.z > 0.0, f"coupling: the tissue holds the simulated probe {cp.offset.z * 1e6:.1f} um above the device, force on the device {cp.force.z:.4f} N upward")
    check(cp.stiffness > 0.0 and cp.passivity_margin > 0.0, f"coupling: gains K {cp.stiffness:.1f} N/m, passivity margin {cp.passivity_margin:.4f} N s/m")
    dev = [t for t in tf.transforms if t.child_frame_id == "probe_device"] if tf else []
    check(bool(dev) and (dev[0].transform.translation.x, dev[0].transform.translation.y, dev[0].transform.translation.z) == want, "/tf: probe_device at the device pose")
else:
    check(False, "coupling decodes (nothing read on rt/palpate/coupling)")
state = first("rt/palpate/mesh/state", rt.DeformedMesh, rel_qos)
check(state is not None and len(state.positions) == 3 * 726, "mesh/state decodes")
contacts = first("rt/palpate/contacts", rt.ContactState, rel_qos)
check(contacts is not None and contacts.tools and contacts.tools[0].name == "probe", "contacts decode")
diag = first("rt/palpate/diagnostics", rt.DiagnosticArray, rel_qos, seconds=2.5)
keys = {kv.key for kv in diag.status[0].values} if diag and diag.status else set()
check({"achieved_rate_hz", "step_time_median_us", "step_time_max_us", "deadline_misses", "max_strain", "total_energy_j", "dropped_inputs"} <= keys, f"diagnostics decode ({sorted(keys)})")

# 5. Services: pause holds the state, reset returns it to rest.
def call(name, req_type, resp_type, req):
    """Calls /palpate/<name> once, as rclpy would, and returns its reply."""
    return rt.ServiceClient(dp, f"palpate/{name}", req_type, resp_type, rel_qos, req.guid).call(req, seconds=5)


resp = call("pause", rt.SetBool_Request, rt.SetBool_Response, rt.SetBool_Request(guid=[1, 2, 3, 4, 5, 6, 7, 8], data=True))
check(resp is not None and resp.success and "paused" in resp.message, f"pause service answers ({resp.message if resp else 'no reply'})")
s1 = first("rt/palpate/mesh/state", rt.DeformedMesh, rel_qos)
time.sleep(0.3)
s2 = first("rt/palpate/mesh/state", rt.DeformedMesh, rel_qos)
check(s1 is not None and s2 is not None and s1.positions == s2.positions and s2.tick > s1.tick, "while paused the state is held and still published")
resp = call("reset", rt.Trigger_Request, rt.Trigger_Response, rt.Trigger_Request(guid=[1, 2, 3, 4, 5, 6, 7, 8]))
check(resp is not None and resp.success and "reset" in resp.message, f"reset service answers ({resp.message if resp else 'no reply'})")
time.sleep(0.1)
s3 = first("rt/palpate/mesh/state", rt.DeformedMesh, rel_qos)
rest = list(topo.rest_positions) if topo is not None else []
check(s3 is not None and rest and max(abs(a - b) for a, b in zip(s3.positions, rest)) == 0.0, "after reset (still paused) the state is the rest state")
resp = call("pause", rt.SetBool_Request, rt.SetBool_Response, rt.SetBool_Request(guid=[1, 2, 3, 4, 5, 6, 7, 8], data=False))
check(resp is not None and resp.success and "resumed" in resp.message, "pause(false) resumes")

# 6. The publisher stops: the tool is retracted (zero force) after its 0.5 s timeout.
clock = run(writer_be, lambda t: 2e-3, 0.5, clock)
stop_t = time.time()
time.sleep(0.8)
drain()
recv.clear()
time.sleep(0.3)
drain()
late = [fz for (tr, st, fz) in recv]
check(bool(late) and max(abs(f) for f in late) == 0.0, f"a stopped publisher's tool is retracted ({len(late)} wrenches after 0.8 s, largest |fz| {max((abs(f) for f in late), default=float('nan'))})")

out, err = server.communicate(timeout=SECONDS + 20)
check(server.returncode == 0, f"the server exits cleanly (rc {server.returncode})")
stats = json.load(open(stats_path))
print("server loop:", json.dumps(stats), flush=True)
check(stats["poses_invalid"] >= 150, f"bad poses dropped and counted ({stats['poses_invalid']})")
check(stats["poses_undecodable"] >= 150, f"undecodable samples (truncated, a string past the data) dropped and counted ({stats['poses_undecodable']} of 200 sent)")
check(stats["retractions"] >= 1, f"retraction counted ({stats['retractions']})")
check(stats["poses_received"] > 1000, f"poses consumed ({stats['poses_received']})")
if failures:
    print(err[-3000:])
print(f"interop: {len(passed)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
