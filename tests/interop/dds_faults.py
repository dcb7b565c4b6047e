"""DDS peers that misbehave, against `palpate serve` (issue 15, item 4), in `.ci/run`
(loopback only; run it inside `unshare -n` after `ip link set lo up`).

While a steady Cyclone DDS rig streams poses at 1 kHz pressing box_rig's ball:
1. 100 peers join and leave, one after another, each with a reader of the wrench
   and a writer of the pose, living 60 ms (each must get a wrench back: matched);
2. a publisher floods the pose topic as fast as Python writes (9 to 21 kHz in runs
   here; the issue's 50 kHz is beyond a Python writer on this machine) for 2 s.
Checks, as counts (no timing is asserted): the loop kept its rate (at most 1 % of
its ticks missed for its own work, the VM's stalls told apart; at least 90 % of its
ticks run), the steady rig's wrenches kept coming through both, and the server's
memory after the 100 peers grew by less than 20 MB (RustDDS forgets a peer when it
leaves). Prints the numbers.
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

import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
DURATION = 30.0
stats_path = os.path.join(tempfile.mkdtemp(), "stats.json")
server = subprocess.Popen([BIN, "serve", "--scene", os.path.join(ROOT, "launch_configs/scenes/box_rig.yaml"), "--duration", str(DURATION), "--stats", stats_path], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


def rss_mb():
    with open(f"/proc/{server.pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


be = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
dp = DomainParticipant(0)
pose_topic = Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped)
w = DataWriter(dp, pose_topic, qos=be)
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))
k = 0


def pose(z=0.027):
    global k
    sec, ns = 4000 + k // 1000, (k % 1000) * 1_000_000
    k += 1
    return rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=sec, nanosec=ns), frame_id="world"), pose=rt.Pose(position=rt.Point(0.02, 0.02, z)))


t0 = time.time()
while time.time() - t0 < 10 and not r.take(N=10):
    w.write(pose())
    time.sleep(0.002)


def stream(seconds, during=None):
    """The steady rig at 1 kHz for `seconds`, calling `during()` between poses;
    returns the wrenches received."""
    got, start, n = 0, time.time(), 0
    while time.time() - start < seconds:
        w.write(pose())
        got += len(r.take(N=1000))
        if during:
            during()
        n += 1
        rt.wait_until(start + n * 1e-3)
    return got


stream(1.0)
rss0 = rss_mb()
# 1. 100 peers join and leave, one at a time, each living 60 ms: long enough to be
#    discovered and to get a wrench back (counted as matched).
peers = {"n": 0, "matched": 0, "cur": None}


def churn():
    cur = peers["cur"]
    if cur is not None and time.time() - cur[0] >= 0.06:
        if cur[2].take(N=100):
            peers["matched"] += 1
        # Leaving: the last references go, and CPython deletes the entities
        # (writer, reader, topics, participant) at once.
        peers["cur"] = cur = None
    if cur is None and peers["n"] < 100:
        p = DomainParticipant(0)
        pr = DataReader(p, Topic(p, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=be)
        pw = DataWriter(p, Topic(p, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=be)
        peers["cur"] = (time.time(), p, pr, pw)
        peers["n"] += 1


got_churn = stream(8.0, churn)
peers["cur"] = None
time.sleep(1.0)
rss1 = rss_mb()
check(peers["n"] == 100 and peers["matched"] >= 90, f"100 peers joined and left, {peers['matched']} of them matched (a wrench received) before leaving")
check(got_churn > 4000, f"the steady rig's wrenches came through the churn ({got_churn} in 8 s)")
check(rss1 - rss0 < 20.0, f"the server's memory after 100 peers: {rss0:.1f} -> {rss1:.1f} MB")
# 2. A flood of poses.
fdp = DomainParticipant(0)
fw = DataWriter(fdp, Topic(fdp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=be)
time.sleep(0.5)
start, flooded = time.time(), 0
msg = pose()
while time.time() - start < 2.0:
    fw.write(msg)
    flooded += 1
rate = flooded / (time.time() - start)
got_after = stream(1.0)
check(got_after > 500, f"after a flood of {flooded} poses ({rate / 1000:.0f} kHz) the steady rig's wrenches come ({got_after} in 1 s)")
server.wait(timeout=DURATION + 20)
stats = json.load(open(stats_path))
print(json.dumps({x: stats[x] for x in ("ticks", "achieved_rate", "deadline_misses", "deadline_misses_stalled", "stalls", "poses_received", "poses_undecodable")}))
# The loop's own misses, apart from those the VM's stalls caused (serve_loop,
# "Stalls"): a VM stalling hard (one run here: 7,840 of 7,924 misses after a stall,
# 27,946 ticks in 30 s) must not fail a loop that kept up with its own work.
own = stats["deadline_misses"] - stats["deadline_misses_stalled"]
check(own <= 0.01 * stats["ticks"] and stats["ticks"] >= 0.9 * DURATION * 1000, f"the loop kept its rate: {stats['ticks']} ticks in {DURATION} s, {stats['deadline_misses']} misses, {own} not after a stall")
if failures:
    print(server.stderr.read()[-2000:] if server.stderr else "")
    sys.exit(1)
print("dds faults: all checks passed")
