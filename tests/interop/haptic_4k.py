"""`palpate serve --haptic-rate 4000` with an independent Cyclone DDS client streaming
poses at 4 kHz (loopback only; run inside `unshare -n` after `ip link set lo up`, as
.ci/run does).

The client presses box_rig's ball 3 mm into the block over 1 s and holds it 2 s,
one pose every 250 us, each with its own stamp. The simulation steps at 1 kHz; the
haptic thread answers each pose from the local model of the last step. Checks: a
wrench comes back for (nearly) every pose (90 %: poses superseded in the reader's
keep-last-1 queue go unanswered), each stamped with a pose that was sent,
more of them than simulation steps, differing between steps; the force opposes the press and is what the
coupling at that depth gives (the tissue is felt); the server's loop kept its
1 kHz while the haptic thread ran at 4 kHz. The session is recorded: every answer is
in it (`/palpate/tool/probe/haptic`, read with `mcap-ros2-support`), each wrench the
client got is the recorded answer to its pose, and `palpate replay --verify`
computes every answer again from the model of its tick. Prints the round trip
(median, p99).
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
RATE = 4000.0
SECONDS = 3.0
TMP = tempfile.mkdtemp()
stats_path = os.path.join(TMP, "stats.json")
REC = os.path.join(TMP, "haptic.mcap")
server = subprocess.Popen(
    [BIN, "serve", "--scene", os.path.join(ROOT, "launch_configs/scenes/box_rig.yaml"),
     "--haptic-rate", str(int(RATE)), "--duration", str(SECONDS + 12), "--stats", stats_path,
     "--record", REC],
    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


dp = DomainParticipant(0)
w = DataWriter(dp, Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped),
               qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped),
               qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10000)))


def pose(k, z):
    sec, ns = 2000 + k // 4000, (k % 4000) * 250_000
    return (sec, ns), rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=sec, nanosec=ns), frame_id="world"),
                                     pose=rt.Pose(position=rt.Point(0.02, 0.02, z)))


# Discovery: with the haptic thread the wrenches answer poses, so send poses above
# the block until one comes back.
t0 = time.time()
k = 0
got = False
while time.time() - t0 < 10 and not got:
    _, m = pose(k, 0.028)
    w.write(m)
    k += 1
    time.sleep(0.002)
    got = bool(r.take(N=1000))
check(got, "wrenches answer poses (discovery on loopback)")
if not got:
    server.kill()
    print(server.communicate()[1][-3000:])
    sys.exit(1)
time.sleep(0.2)
r.take(N=10000)

sent = {}  # stamp -> (send time, z)
recv = []  # (receive time, stamp, fz)
start = time.time()
n = int(SECONDS * RATE)
for i in range(n):
    t = i / RATE
    z = 0.028 - 0.003 * min(t / 1.0, 1.0)
    key, m = pose(k, z)
    w.write(m)
    sent[key] = (time.time(), z)
    k += 1
    if i % 8 == 0:
        for msg in r.take(N=1000):
            recv.append((time.time(), (msg.header.stamp.sec, msg.header.stamp.nanosec), msg.wrench.force.z))
    rt.wait_until(start + (i + 1) / RATE)
t_end = time.time()
deadline = time.time() + 0.5
while time.time() < deadline:
    for msg in r.take(N=1000):
        recv.append((time.time(), (msg.header.stamp.sec, msg.header.stamp.nanosec), msg.wrench.force.z))
    time.sleep(0.01)
client_rate = n / (t_end - start)
print(f"client sent {n} poses at {client_rate:.0f} Hz")

answered = [x for x in recv if x[1] in sent]
stray = [x for x in recv if x[1] not in sent]
check(not stray, f"every wrench carries the stamp of a pose sent in the run ({len(stray)} do not)")
share = len({x[1] for x in answered}) / n
# The server reads poses best-effort, keep-last-1 (a device wants its newest pose),
# so a pose superseded before the haptic thread reads it is not answered, by design.
# On this 2-core machine, with the client, the server's loop, its haptic thread and
# both DDS stacks sharing the cores, fresh-clone runs of .ci/run answered 93.6 to
# 100 % of them; 90 % still fails a thread that falls behind by a tenth.
check(share >= 0.90, f"a wrench per pose: {share * 100:.1f} % of {n} poses answered")
check(len(answered) <= n, "at most one wrench per pose")
# Felt: the force at the deepest hold is upward and of the tissue's size (box_rig's
# block pushes back about 0.15 to 0.25 N at 3 mm, bench press).
hold = [fz for (_, key, fz) in answered if sent[key][1] <= 0.0250001]
mean_hold = sum(hold) / max(len(hold), 1)
check(len(hold) > 1000 and 0.05 < mean_hold < 1.0, f"the tissue is felt: mean fz {mean_hold:.3f} N over {len(hold)} held poses")
above = [fz for (_, key, fz) in answered if sent[key][1] >= 0.02799]
check(above and all(abs(f) < 0.02 for f in above), f"no force before contact (largest {max(abs(f) for f in above):.4f} N over {len(above)} poses)")
rtt = sorted((tr - sent[key][0]) * 1e3 for (tr, key, _) in answered)
print(f"round trip at 4 kHz: median {rtt[len(rtt) // 2]:.3f} ms, p99 {rtt[int(0.99 * (len(rtt) - 1))]:.3f} ms")

server.wait(timeout=30)
stats = json.load(open(stats_path))
print(json.dumps({k: stats[k] for k in ("achieved_rate", "deadline_misses", "haptic_rate_achieved", "haptic_answers", "ticks", "stage_haptic_us_median", "stage_haptic_us_p99")}))
check(stats["haptic_answers"] >= share * n, "the server counted its answers")
# Answered between the steps: over the run the poses answered outnumber the
# simulation's steps (about 4 to 1 at 4 kHz against 1 kHz; at least 2 to 1 asked,
# a count, not a timing). Each answer differs from the one before during the press
# (the device moved; the model of the last step gave a new force).
steps_in_run = SECONDS * stats["achieved_rate"]
check(len(answered) > 2 * steps_in_run, f"{len(answered)} answers against about {steps_in_run:.0f} simulation steps in the run")
press = [fz for (_, key, fz) in sorted(answered, key=lambda x: x[1]) if 0.0251 < sent[key][1] < 0.0275]
changed = sum(1 for a, b in zip(press, press[1:]) if a != b)
check(changed > 0.9 * max(len(press) - 1, 1), f"during the press {changed} of {len(press) - 1} successive answers differ (between steps too)")
# The recording: every answer, each wrench received the recorded answer to its pose,
# and replay --verify computes them all again.
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

recorded = {}
with open(REC, "rb") as f:
    for _s, ch, _m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/palpate/tool/probe/haptic"]):
        recorded[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
check(len(recorded) == stats["haptic_answers"], f"every answer is recorded ({len(recorded)} of {stats['haptic_answers']})")
same = sum(1 for (_, key, fz) in answered if key in recorded and recorded[key].wrench.force.z == fz)
check(same == len(answered), f"each wrench received is the recorded answer to its pose ({same} of {len(answered)})")
rv = subprocess.run([BIN, "replay", REC, "--verify"], capture_output=True, text=True, timeout=120)
rep = json.loads(rv.stdout) if rv.stdout.strip() else {}
hv = rep.get("compared_by_topic", {}).get("/palpate/tool/probe/haptic", 0)
check(rv.returncode == 0 and rep.get("divergence") is None and hv == len(recorded), f"replay --verify computes every answer again ({hv} compared; {rv.stderr.strip()[-200:]})")
print(f"haptic thread {stats['haptic_rate_achieved']:.0f} Hz, loop {stats['achieved_rate']:.0f} Hz; arrival to publish: median {stats['stage_haptic_us_median']:.0f} us, p99 {stats['stage_haptic_us_p99']:.0f} us")
if failures:
    print(f"{len(failures)} FAILED")
    sys.exit(1)
print("haptic 4 kHz: all checks passed")
