"""DDS peers that misbehave, against `palpate serve` (issue 15, item 4), in `.ci/run`
(loopback only; run it inside `unshare -n` after `ip link set lo up`).

While a steady Cyclone DDS rig streams poses at 1 kHz pressing box_rig's ball:
1. 100 peers join and leave, one after another, each with a reader of the wrench
   and a writer of the pose, living 60 ms (each must get a wrench back: matched);
2. a publisher floods the pose topic at 50 kHz for 2 s (pre-packed samples through
   the binding's C layer, `ros_types.RawWriter`);
3. oversized samples: poses with a 4 MB frame_id (dropped by the patched RustDDS at
   their first fragment, `vendor/README.md`) and with a 4 kB one (dropped by the
   node before the recording);
4. service clients that never take their replies (one whose reply reader is never
   read, one with none), a client whose requests are truncated (4 bytes where the
   request header alone takes 16: undecodable, dropped unanswered and counted),
   then a well-behaved client calling pause and resume;
5. the server's process stopped for 0.1 s and continued, five times (SIGSTOP, SIGCONT: Ctrl-Z
   and `fg`, a debugger attaching, a system suspend), which ends DDS's waits with
   EINTR: the unpatched RustDDS left its event loops there, and the server ran on
   deaf (`vendor/README.md`, fix 10).
Checks, as counts (no timing is asserted): the loop kept its rate (at most 1 % of
its ticks missed for its own work, the VM's stalls told apart; at least 90 % of its
ticks run), the steady rig's wrenches kept coming through all of it, the server's
memory grew by less than 20 MB over each part (RustDDS forgets a peer when it
leaves), each oversized sample was counted where it was dropped, and the
well-behaved client was answered. Prints the numbers.
"""
import json
from dataclasses import dataclass, field
import os
import signal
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
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, uint8  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
DURATION = 45.0
TRUNCATED = 50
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
raw = rt.RawWriter(fw)
flood = rt.pack_pose(4000, 0, 0.02, 0.02, 0.027)
start, flooded = time.time(), 0
while time.time() - start < 2.0:
    # 50 samples a millisecond: 50 kHz.
    for _ in range(50):
        raw.write_bytes(flood, 4000, 0, (0.02, 0.02, 0.027))
    flooded += 50
    rt.wait_until(start + flooded / 50_000)
rate = flooded / (time.time() - start)
got_after = stream(1.0)
check(rate >= 40_000, f"the flood reached {rate / 1000:.1f} kHz ({flooded} poses in 2 s; 50 kHz asked)")
check(got_after > 500, f"after a flood of {flooded} poses ({rate / 1000:.0f} kHz) the steady rig's wrenches come ({got_after} in 1 s)")
# 3. Oversized samples: 10 poses whose frame_id is 4 MB (DDS fragments them; the
#    patched RustDDS drops each at its first fragment, before allocating it:
#    dds_oversized_samples), then 200 whose frame_id is 4 kB (reassembled, then
#    dropped by the node before the recording: oversized_inputs).
odp = DomainParticipant(0)
ow = DataWriter(odp, Topic(odp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=be)
time.sleep(0.5)
rss2 = rss_mb()
huge, big = pose(), pose()
huge.header.frame_id = "x" * 4_000_000
big.header.frame_id = "y" * 4000
for _ in range(10):
    ow.write(huge)
    stream(0.1)
for _ in range(200):
    ow.write(big)
    stream(0.005)
got_big = stream(1.0)
rss3 = rss_mb()
check(rss3 - rss2 < 20.0, f"the server's memory after 10 samples of 4 MB and 200 of 4 kB: {rss2:.1f} -> {rss3:.1f} MB")
check(got_big > 500, f"after the oversized samples the steady rig's wrenches come ({got_big} in 1 s)")
# 4. Service clients that never take their replies: 300 pause(false) requests from
#    a client whose reply reader (reliable, keep all) is never read, 100 from one
#    with no reply reader at all; then a client as rclpy's is gets its answers.
reliable = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10))
deaf = []
for with_reader in (True, False):
    sdp = DomainParticipant(0)
    rq = DataWriter(sdp, Topic(sdp, "rq/palpate/pauseRequest", rt.SetBool_Request), qos=reliable)
    rr = DataReader(sdp, Topic(sdp, "rr/palpate/pauseReply", rt.SetBool_Response), qos=Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepAll)) if with_reader else None
    deaf.append((sdp, rq, rr))
    t0 = time.time()
    while time.time() - t0 < 10 and not rq.get_matched_subscriptions():
        stream(0.01)
    stream(0.3)
    for i in range(300 if with_reader else 100):
        rq.write(rt.SetBool_Request(guid=[9, 9, 9, 9, 0, 0, 0, 1 + int(with_reader)], seq_low=i + 1, data=False))
        stream(0.002)


@dataclass
class TruncatedSetBool(IdlStruct, typename="std_srvs::srv::dds_::SetBool_Request_"):
    guid: array[uint8, 4] = field(default_factory=lambda: [7, 7, 7, 7])


sdp = DomainParticipant(0)
rq = DataWriter(sdp, Topic(sdp, "rq/palpate/pauseRequest", TruncatedSetBool), qos=reliable)
deaf.append((sdp, rq, None))
t0 = time.time()
while time.time() - t0 < 10 and not rq.get_matched_subscriptions():
    stream(0.01)
stream(0.3)
for _ in range(TRUNCATED):
    rq.write(TruncatedSetBool())
    stream(0.01)
stream(1.0)
rss4 = rss_mb()
answers = []
client = rt.ServiceClient(dp, "palpate/pause", rt.SetBool_Request, rt.SetBool_Response, Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(1)), [5, 5, 5, 5, 0, 0, 0, 1])
for data in (True, False):
    resp = client.call(rt.SetBool_Request(data=data), seconds=8)
    answers.append(bool(resp and resp.success))
    stream(0.2)
check(answers == [True, True], f"after 400 replies never taken and {TRUNCATED} truncated requests, a client's pause and resume are answered ({answers})")
check(rss4 - rss3 < 20.0, f"the server's memory after them: {rss3:.1f} -> {rss4:.1f} MB")
deaf.clear()
# 5. Stopped and continued: the wrenches still come, and a service is answered.
#    Five times, so that each of DDS's threads is caught in its wait at least once;
#    then a new peer must still be discovered (RustDDS's discovery thread alive).
for _ in range(5):
    os.kill(server.pid, signal.SIGSTOP)
    time.sleep(0.1)
    os.kill(server.pid, signal.SIGCONT)
    stream(0.2)
got_cont = stream(1.0)
resp = client.call(rt.SetBool_Request(data=False), seconds=8)
late = DomainParticipant(0)
late_r = DataReader(late, Topic(late, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=be)
t0, late_got = time.time(), 0
while time.time() - t0 < 5 and not late_got:
    stream(0.05)
    late_got = len(late_r.take(N=100))
check(got_cont > 500, f"after the server was stopped 5 times for 0.1 s and continued, the steady rig's wrenches come ({got_cont} in 1 s)")
check(bool(resp and resp.success), "after the stops and continues, a service call is answered")
check(late_got > 0, f"after them a new peer is discovered and gets wrenches ({late_got} within {time.time() - t0:.1f} s)")
server.wait(timeout=DURATION + 20)
stats = json.load(open(stats_path))
print(json.dumps({x: stats[x] for x in ("ticks", "achieved_rate", "deadline_misses", "deadline_misses_stalled", "stalls", "poses_received", "poses_undecodable", "poses_oversized", "dds_oversized_samples", "service_requests", "service_requests_undecodable")}))
check(stats["dds_oversized_samples"] >= 8, f"DDS dropped the 4 MB samples before allocating them, counted: {stats['dds_oversized_samples']} of 10")
check(150 <= stats["poses_oversized"] <= 200, f"the node dropped the 4 kB poses, counted: {stats['poses_oversized']} of 200 (best effort may lose some)")
check(TRUNCATED - 5 <= stats["service_requests_undecodable"] <= TRUNCATED, f"the truncated requests were dropped and counted: {stats['service_requests_undecodable']} of {TRUNCATED}")
check(stats["service_requests"] >= 12, f"the loop acted on the requests that reached it: {stats['service_requests']} (of 402; the server's request reader keeps the last 10 of a burst)")
# The loop's own misses, apart from those the VM's stalls caused (serve_loop,
# "Stalls"): a VM stalling hard (one run here: 7,840 of 7,924 misses after a stall,
# 27,946 ticks in 30 s) must not fail a loop that kept up with its own work.
own = stats["deadline_misses"] - stats["deadline_misses_stalled"]
check(own <= 0.01 * stats["ticks"] and stats["ticks"] >= 0.9 * DURATION * 1000, f"the loop kept its rate: {stats['ticks']} ticks in {DURATION} s, {stats['deadline_misses']} misses, {own} not after a stall")
if failures:
    print(server.stderr.read()[-2000:] if server.stderr else "")
    sys.exit(1)
print("dds faults: all checks passed")
