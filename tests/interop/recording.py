"""Recordings as users open them, in `.ci/run` (inside `unshare -n -m`).

Given the MCAP file that `palpate serve --record` wrote during tests/interop/ros_loopback.py
(a Cyclone DDS client pressing, sending bad poses, pausing, resetting, going silent):

1. independent readers decode every channel: Python `mcap` with `mcap-ros2-support`,
   and `rosbags`; they agree on the counts;
2. the loop events (pose taken, retraction, reset, pause, resume) and every pose as
   received (bad ones too, publish time = header stamp) are in it;
3. `palpate replay --verify` passes; with one parameter changed it fails naming tick,
   topic and field;
4. `palpate replay --publish` drives a second live server, whose own recording
   receives the poses;
5. SIGKILL during a recording: after `palpate mcap recover`, the readers get
   everything up to at most about 100 ms before the kill (measured, three kills);
6. a full disk (a 600 kB tmpfs): the server keeps simulating, reports the error, and
   what was written stays recoverable;
7. a rosbag2-style log written by `mcap-ros2-support` (PoseStamped on /phantom/pose)
   drives box_rig through `--map`, and the recording of that replay verifies.

Prints "recording: N passed, M failed" and the measured numbers.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.highlevel import AnyReader

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
SCENES = os.path.join(ROOT, "launch_configs", "scenes")
REC = sys.argv[1]
TMP = tempfile.mkdtemp()

failures = []
passed = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    (passed if ok else failures).append(what)


def palpate(*args, timeout=120):
    return subprocess.run([BIN, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def read_mcap(path, keep=()):
    """Counts per topic with mcap + mcap-ros2-support; the decoded messages of `keep`."""
    counts, kept = Counter(), {t: [] for t in keep}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic in kept:
                kept[channel.topic].append((message, msg))
    return counts, kept


def read_rosbags(path):
    counts = Counter()
    with AnyReader([Path(path)]) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
    return counts


# 1. Independent readers.
TOPICS = ["/palpate/tool/probe/pose", "/palpate/loop/events", "/palpate/tool/probe/wrench", "/clock", "/palpate/mesh/state", "/palpate/contacts", "/palpate/coupling", "/palpate/mesh/topology", "/palpate/diagnostics"]
counts, kept = read_mcap(REC, keep=["/palpate/tool/probe/pose", "/palpate/loop/events", "/palpate/tool/probe/wrench", "/palpate/coupling"])
check(all(counts[t] > 0 for t in TOPICS), f"mcap-ros2-support decodes every channel ({dict(counts)})")
# The coupling's state, one per mesh state; while the device is held, the offset is
# the simulated probe's position minus the device's.
coup = [m for _, m in kept["/palpate/coupling"]]
held = [t for m in coup for t in m.tools if t.name == "probe" and t.has_device]
off_ok = all(abs((t.tool_pose.position.z - t.device_pose.position.z) - t.offset.z) < 1e-12 for t in held)
check(counts["/palpate/coupling"] == counts["/palpate/mesh/state"] and held and off_ok and max(t.force.z for t in held) > 0.02, f"/palpate/coupling: one per mesh state ({len(coup)}), {len(held)} with the device held, offset = tool - device, largest force on the device {max((t.force.z for t in held), default=0):.3f} N")
rb = read_rosbags(REC)
check(rb == counts, "rosbags decodes every channel, with the same counts")
size = os.path.getsize(REC)
ticks = counts["/clock"]
print(f"recording: {size / 1e6:.2f} MB for {ticks} ticks: {size / ticks * 1000 / 1e6:.2f} MB per simulated second at 1 kHz", flush=True)

# 2. Events and poses as received.
kinds = Counter(m.kind for _, m in kept["/palpate/loop/events"])
check(all(kinds[k] > 0 for k in range(5)), f"loop events of every kind: pose, retract, reset, pause, resume ({dict(kinds)})")
poses = kept["/palpate/tool/probe/pose"]
bad = sum(1 for _, m in poses if not all(abs(v) < 1e300 for v in (m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x, m.pose.orientation.w)))
check(bad >= 100, f"bad poses are recorded as received ({bad} non-finite)")
stamp_ok = all(rec.publish_time == m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for rec, m in poses)
check(stamp_ok and len(poses) >= kinds[0], f"poses: publish time = header stamp; {len(poses)} received, {kinds[0]} taken by the loop")

# 3. Verify, and a changed parameter.
r = palpate("replay", REC, "--verify")
rep = json.loads(r.stdout) if r.stdout.strip() else {}
check(r.returncode == 0 and rep.get("divergence") is None and rep.get("compared", 0) > ticks, f"replay --verify passes ({rep.get('compared')} outputs, {rep.get('events')} events, {rep.get('ticks')} ticks)")
r = palpate("replay", REC, "--verify", "--set", "material.young_modulus=5050")
check(r.returncode == 1 and "diverges" in r.stderr and "tick " in r.stderr and "field " in r.stderr, "with young_modulus changed, replay --verify fails and says where: " + r.stderr.strip().splitlines()[-1][:200])

# 4. Republish into a live server that records what it receives.
live = os.path.join(TMP, "live.mcap")
span = (max(m.log_time for m, _ in poses) - min(m.log_time for m, _ in poses)) * 1e-9
speed = 2.0
server = subprocess.Popen([BIN, "serve", "--scene", os.path.join(SCENES, "box_rig.yaml"), "--duration", str(span / speed + 5.0), "--record", live], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
time.sleep(1.0)
r = palpate("replay", REC, "--publish", "--speed", str(speed), "--wait", "1.5", timeout=span + 60)
pub = json.loads(r.stdout) if r.returncode == 0 else {}
server.communicate(timeout=span + 60)
lc, lk = read_mcap(live, keep=["/palpate/tool/probe/pose", "/palpate/tool/probe/wrench"])
finite = lambda m: all(abs(v) < 1e300 for v in (m.pose.position.x, m.pose.position.z))  # noqa: E731
sent = {(m.pose.position.x, m.pose.position.z) for _, m in poses if finite(m)}
got = [(m.pose.position.x, m.pose.position.z) for _, m in lk["/palpate/tool/probe/pose"] if finite(m)]
share = sum(1 for g in got if g in sent) / max(1, len(got))
fmax = max((abs(m.wrench.force.z) for _, m in lk["/palpate/tool/probe/wrench"]), default=0.0)
check(r.returncode == 0 and len(got) >= 0.9 * pub.get("poses", 1) and share == 1.0 and fmax > 0.02, f"replay --publish drives a live server: {pub.get('poses')} poses and {pub.get('clock')} clock messages published at x{speed}, {len(got)} received and recorded, largest |fz| {fmax:.3f} N")


# 5. SIGKILL during a recording.
def kill_after(seconds):
    path = os.path.join(TMP, f"killed_{seconds}.mcap")
    p = subprocess.Popen([BIN, "serve", "--scene", os.path.join(SCENES, "box_demo.yaml"), "--duration", "30", "--record", path], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(seconds)
    t_kill = time.time_ns()
    p.send_signal(signal.SIGKILL)
    p.wait()
    fixed = path.replace(".mcap", "_recovered.mcap")
    r = palpate("mcap", "recover", path, fixed)
    if r.returncode != 0:
        return None, r.stderr
    c, k = read_mcap(fixed, keep=["/palpate/tool/probe/wrench"])
    last = max(m.log_time for m, _ in k["/palpate/tool/probe/wrench"])
    v = palpate("replay", fixed, "--verify")
    return (t_kill - last) / 1e6, (c, read_rosbags(fixed), v.returncode)


losses = []
for s in (2.0, 2.6, 3.3):
    loss, extra = kill_after(s)
    if loss is None:
        check(False, f"mcap recover after SIGKILL: {extra}")
        continue
    c, rbc, vrc = extra
    losses.append(loss)
    check(c == rbc and c["/palpate/tool/probe/wrench"] > 1000 and vrc == 0, f"killed at {s} s: recovered, both readers decode it ({c['/palpate/tool/probe/wrench']} wrenches), and it verifies; lost the last {loss:.0f} ms")
print("sigkill loss (ms):", ", ".join(f"{x:.0f}" for x in losses), flush=True)
check(bool(losses) and max(losses) <= 150.0, f"at most about 100 ms lost after SIGKILL (largest {max(losses, default=float('nan')):.0f} ms)")

# 6. A full disk.
disk = os.path.join(TMP, "disk")
os.makedirs(disk)
m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", disk], capture_output=True, text=True)
if m.returncode != 0:
    check(False, f"a 600 kB tmpfs for the full-disk test (run inside unshare -m as root): {m.stderr.strip()}")
else:
    full = os.path.join(disk, "full.mcap")
    stats = os.path.join(TMP, "full_stats.json")
    r = subprocess.run([BIN, "serve", "--scene", os.path.join(SCENES, "box_demo.yaml"), "--duration", "3", "--record", full, "--stats", stats], capture_output=True, text=True, timeout=60)
    st = json.load(open(stats)) if os.path.exists(stats) else {}
    err = (st.get("recording") or {}).get("error") or ""
    check(r.returncode == 0 and st.get("ticks", 0) > 2000 and "No space" in err and "recording stopped" in r.stderr, f"full disk: the server kept simulating ({st.get('ticks')} ticks) and reported '{err}'")
    fixed = os.path.join(TMP, "full_recovered.mcap")
    rr = palpate("mcap", "recover", full, fixed)
    c = read_mcap(fixed)[0] if rr.returncode == 0 else Counter()
    check(rr.returncode == 0 and c["/palpate/tool/probe/wrench"] > 100, f"what reached the full disk is recovered and readable ({c['/palpate/tool/probe/wrench']} wrenches)")
    subprocess.run(["umount", disk])

# 7. A rosbag2-style log from an independent writer drives a replay.
POSE_DEF = """std_msgs/Header header
Pose pose
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""
bag = os.path.join(TMP, "phantom.mcap")
with open(bag, "wb") as f:
    w = Ros2Writer(f)
    schema = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_DEF)
    t0 = 1_760_000_000_000_000_000
    for i in range(750):  # 1.5 s at 500 Hz, pressing to 3 mm in the first second
        t = i / 500.0
        depth = 0.003 * min(1.0, t)
        msg = {"header": {"stamp": {"sec": 100 + int(t), "nanosec": int((t % 1) * 1e9)}, "frame_id": "phantom"}, "pose": {"position": {"x": 0.02, "y": 0.02, "z": 0.028 - depth}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}
        w.write_message("/phantom/pose", schema, msg, log_time=t0 + int(t * 1e9), publish_time=t0 + int(t * 1e9), sequence=i)
    w.finish()
out = os.path.join(TMP, "phantom_replay.mcap")
r = palpate("replay", bag, "--scene", os.path.join(SCENES, "box_rig.yaml"), "--map", "/phantom/pose=probe", "--record", out)
rep = json.loads(r.stdout) if r.returncode == 0 else {}
check(r.returncode == 0 and rep.get("max_force", 0) > 0.05 and rep.get("events") == 750, f"a PoseStamped log from mcap-ros2-support drives box_rig (750 poses, largest force {rep.get('max_force', 0):.3f} N) {r.stderr.strip()[-200:]}")
v = palpate("replay", out, "--verify")
c = read_mcap(out)[0]
check(v.returncode == 0 and c == read_rosbags(out) and c["/palpate/tool/probe/pose"] == 750, "its recording decodes in both readers and verifies")

print(f"recording: {len(passed)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
