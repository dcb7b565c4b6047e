"""`palpate serve --step-on-pose` with an independent Cyclone DDS client, in `.ci/run`
(loopback only; run it inside `unshare -n` after `ip link set lo up`).

The client streams poses at 1 kHz (its own clock) for 4 s, pressing box_rig's ball
1 mm in. Checks, as counts and orders (no timing is asserted): the loop started
every tick on a pose's arrival that had one (`ticks_on_pose` in `--stats`, at
least 90 % of the poses it took; at least half the poses sent are taken and
answered, delivery being the machine's), it kept one step a period (ticks within 1 % of the rate times
the run), every wrench carries the stamp of a pose sent, and the force is felt.
Prints the pose's wait for its tick and the round trip (median, p99) for the
record.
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
SECONDS, DURATION = 4.0, 9.0
stats_path = os.path.join(tempfile.mkdtemp(), "stats.json")
server = subprocess.Popen([BIN, "serve", "--scene", os.path.join(ROOT, "launch_configs/scenes/box_rig.yaml"), "--step-on-pose", "--duration", str(DURATION), "--stats", stats_path], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


dp = DomainParticipant(0)
w = DataWriter(dp, Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))
t0 = time.time()
while time.time() - t0 < 10 and not r.take(N=10):
    time.sleep(0.01)
sent, rtt, fz = {}, [], []
start = time.time()
k = 0
while time.time() - start < SECONDS:
    t = time.time() - start
    depth = min(t / 1.0, 1.0) * 1e-3
    sec, ns = 3000 + k // 1000, (k % 1000) * 1_000_000
    w.write(rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=sec, nanosec=ns), frame_id="world"), pose=rt.Pose(position=rt.Point(0.02, 0.02, 0.028 - depth))))
    sent[(sec, ns)] = time.time()
    for m in r.take(N=100):
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        if key in sent:
            rtt.append((time.time() - sent[key]) * 1e3)
            fz.append(m.wrench.force.z)
        elif key[0] >= 3000:
            check(False, f"a wrench with a stamp never sent ({key})")
    k += 1
    rt.wait_until(start + k * 1e-3)
server.wait(timeout=30)
stats = json.load(open(stats_path))
rtt.sort()
print(f"round trip: median {rtt[len(rtt) // 2]:.3f} ms, p99 {rtt[int(0.99 * (len(rtt) - 1))]:.3f} ms over {len(rtt)}; pose's wait for its tick: median {stats['stage_wait_us_median']:.0f} us, p99 {stats['stage_wait_us_p99']:.0f} us", flush=True)
# Delivery (best effort, keep last 1 on both sides) is the machine's: a fresh-clone
# CI run on a VM stalling 200 times a second took 2,708 of 4,000 poses, quiet runs
# 3,998. The option's own promise is the ratio: every pose taken started its tick.
check(stats["ticks_on_pose"] >= 0.9 * stats["poses_received"] and stats["poses_received"] > 0.5 * k, f"ticks started on a pose: {stats['ticks_on_pose']} of {stats['poses_received']} poses taken ({k} sent)")
check(abs(stats["ticks"] - DURATION * 1000) < 0.01 * DURATION * 1000, f"one step a period: {stats['ticks']} ticks in {DURATION} s")
check(len(rtt) > 0.5 * k and max(fz[-500:]) > 0.01, f"wrenches answer the poses ({len(rtt)} of {k}), the press is felt (fz {max(fz[-500:]):.4f} N)")
if failures:
    print(server.stderr.read()[-2000:] if server.stderr else "")
    sys.exit(1)
print("step on pose: all checks passed")
