"""Latency bench of `palpate serve`: a Cyclone DDS client (as rclpy would be) streams
poses at 1 kHz for 30 s that press a ball 2 mm into the seed-size model
(launch_configs/scenes/seed_rig.yaml) and times each pose-to-wrench round trip (a
wrench carries the stamp of the pose it answers). Prints the round trip median and
p99 and the server's loop statistics (achieved rate, period jitter, deadline
misses, and the stages inside the server: pose arrival to the tick that takes it,
the step, the hand-off to the publisher thread, the DDS publish call); writes them
as JSON to the path in argv[1] if given. PALPATE_LATENCY_SCENE picks another scene
(e.g. launch_configs/scenes/box_rig.yaml), PALPATE_LATENCY_SECONDS the length. Loopback only: run it
inside `unshare -n` after `ip link set lo up`.
"""
import json
import os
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

SECONDS = float(os.environ.get("PALPATE_LATENCY_SECONDS", "30"))
import palpate_bin  # noqa: E402

SCENE = os.environ.get("PALPATE_LATENCY_SCENE", "launch_configs/scenes/seed_rig.yaml")
BIN = palpate_bin.find()
stats_path = os.path.join(tempfile.mkdtemp(), "stats.json")
server = subprocess.Popen([BIN, "serve", "--scene", os.path.join(ROOT, SCENE), "--duration", str(SECONDS + 6), "--stats", stats_path] + os.environ.get("PALPATE_LATENCY_ARGS", "").split(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
dp = DomainParticipant(0)
w = DataWriter(dp, Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))
t0 = time.time()
while time.time() - t0 < 10 and not r.take(N=10):
    time.sleep(0.01)
sent = {}
rtt = []
start = time.time()
k = 0
while time.time() - start < SECONDS:
    t = time.time() - start
    depth = min(t / 2.0, 1.0) * 2e-3
    sec, ns = 1000 + k // 1000, (k % 1000) * 1_000_000
    w.write(rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=sec, nanosec=ns), frame_id="world"), pose=rt.Pose(position=rt.Point(0.0, 0.0, 0.028 - depth))))
    sent[(sec, ns)] = time.time()
    for m in r.take(N=100):
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        if key in sent:
            rtt.append((time.time() - sent.pop(key)) * 1e3)
    k += 1
    rt.wait_until(start + k * 1e-3)
server.wait(timeout=30)
stats = json.load(open(stats_path))
rtt.sort()
res = {
    "poses_sent": k,
    "round_trips": len(rtt),
    "rtt_ms_median": rtt[len(rtt) // 2] if rtt else None,
    "rtt_ms_p99": rtt[int(0.99 * (len(rtt) - 1))] if rtt else None,
    "server": stats,
}
print(json.dumps(res, indent=2))
if len(sys.argv) > 1:
    json.dump(res, open(sys.argv[1], "w"), indent=2)
