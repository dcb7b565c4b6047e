"""`palpate serve` with a stderr that nobody reads keeps serving, in `.ci/run`
(inside `unshare -n`, after `ip link set lo up`, like the other interop scripts).

    python3 tests/interop/stderr_unread.py

A supervisor or a test harness that pipes the server's stderr and reads it only at
the end fills the pipe (64 KiB by default), and a write to a full pipe blocks. Before the
log and the status lines went through a queue of their own (palpate::console), the
thread that wrote the next line stopped there: the loop at its next status line,
RustDDS's event loop at its next error, and with it every reader and writer (CI saw
a secure rig that never matched: its server's RustDDS errors had filled the test's
pipe). Here the server logs everything (RUST_LOG=trace, about 6 KiB a second) into
a pipe shrunk to one page (F_SETPIPE_SZ, 4 KiB) that this script does not read,
while an independent Cyclone DDS rig streams poses at 1 kHz for 6 s, pressing the
block, and reads the wrenches.
Checks:

1. The server ends by itself (`--duration 8`) within 25 s of starting (a blocked
   write would hang it for good) and exits 0.
2. The rig got wrenches, and got them to the end: in the last second it streamed
   (the pipe long full by then, check 4) at least a third as many as in its first
   one after the first wrench, with the press felt.
3. The loop ran: at least 90 % of the 8,000 ticks of 8 s (`--stats`).
4. The pipe was full from the first seconds on: what the script reads from it
   afterwards (at most the pipe's 4 KiB; the rest, queued, is given up at exit)
   holds no status line later than `t 3.0 s`, while the loop ran for 8 s. Lines
   that found the queue full are counted (`stderr_lines_dropped`, printed as seen).
"""
import fcntl
import json
import os
import re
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
DURATION, STREAM = 8.0, 6.0
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


stats_path = os.path.join(tempfile.mkdtemp(prefix="palpate-stderr-"), "stats.json")
# The pipe, one page deep, made before the server can write into it (a pipe holding
# more than the new size cannot be shrunk).
rd, wr = os.pipe()
PIPE_BYTES = fcntl.fcntl(wr, getattr(fcntl, "F_SETPIPE_SZ", 1031), 4096)
t0 = time.time()
server = subprocess.Popen(
    [BIN, "serve", "--scene", os.path.join(ROOT, "launch_configs/scenes/box_rig.yaml"),
     "--duration", str(DURATION), "--stats", stats_path],
    stdout=subprocess.DEVNULL, stderr=wr, env=dict(os.environ, RUST_LOG="trace"))
os.close(wr)

dp = DomainParticipant(0)
w = DataWriter(dp, Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))
first, last, fz = 0, 0, []
start = time.time()
first_at = None
k = 0
while time.time() - start < STREAM:
    t = time.time() - start
    depth = min(t / 1.0, 1.0) * 1e-3
    w.write(rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=4000 + k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id="world"),
                           pose=rt.Pose(position=rt.Point(0.02, 0.02, 0.028 - depth))))
    for m in r.take(N=100):
        now = time.time() - start
        if first_at is None:
            first_at = now
        if now < first_at + 1.0:
            first += 1
        if now > STREAM - 1.0:
            last += 1
            fz.append(m.wrench.force.z)
    k += 1
    rt.wait_until(start + k * 1e-3)
try:
    server.wait(timeout=max(1.0, 25 - (time.time() - t0)))
    ended = round(time.time() - t0, 1)
except subprocess.TimeoutExpired:
    ended = None
    server.kill()
    server.wait()
with os.fdopen(rd, "rb") as f:
    err = f.read()
check(ended is not None and server.returncode == 0,
      f"the server ended by itself, exit {server.returncode}, {ended} s after it started (at most 25 s; --duration {DURATION})")
check(first > 100 and last >= first / 3 and fz and max(fz) > 0.01,
      f"the rig got wrenches to the end: {first} in the first second after the first ({first_at if first_at is None else round(first_at, 2)} s), {last} in the last, fz up to {max(fz) if fz else 0:.3f} N ({k} poses sent)")
try:
    with open(stats_path) as f:
        st = json.load(f)
except (OSError, ValueError) as e:
    st = {}
    check(False, f"the server's statistics: {e}")
ticks = st.get("ticks", 0)
check(ticks >= 0.9 * DURATION * 1000, f"its loop ran {ticks} ticks (at least {int(0.9 * DURATION * 1000)})")
seen = [float(x) for x in re.findall(rb"palpate: t ([0-9.]+) s", err)]
check(len(err) > PIPE_BYTES // 2 and max(seen, default=0.0) <= 3.0,
      f"its stderr was full from the first seconds on: {len(err)} bytes read afterwards (the pipe holds {PIPE_BYTES}), the latest status line read t {max(seen, default=None)} s; lines dropped from the full queue: {st.get('stderr_lines_dropped')}")
if failures:
    print(f"stderr_unread: {len(failures)} failed", flush=True)
    sys.exit(1)
print("stderr_unread: all checks passed", flush=True)
