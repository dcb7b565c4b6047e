"""DDS peers that die without leaving, against `palpate serve` (issue 15), in `.ci/run`
(loopback only; run it inside `unshare -n` after `ip link set lo up`).

A peer that is killed (or whose last datagrams are lost) never disposes of itself:
the server's DDS (RustDDS) forgets it only when its lease runs out, and then keeps
its readers and writers in an "attic" in case it comes back. Unpatched, that attic
was never emptied: every such peer cost the server a kilobyte or two for as long as
it ran (vendor/README.md, fix 13). Now the attic keeps a lost peer for a minute
(`ATTIC_RETENTION`) and at most 1,024 of them, and the server's diagnostics say how
many it keeps (`dds_lost_peers_kept`).

Twelve Cyclone DDS peers, each its own process with a lease of 1 s, match the
server (each gets a wrench back for its pose), then are killed with SIGKILL. The
server's diagnostics must then count the twelve (their leases ran out), still
count them 20 s later (kept for their return), and count none within 100 s of
the kill (forgotten after the minute). Meanwhile a steady rig streams poses at
1 kHz and must keep getting wrenches. Prints the numbers.
"""
import os
import signal
import subprocess
import sys
import tempfile
import threading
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

PEERS = 12
DURATION = 150.0

# A peer: its own process, a lease of 1 s, a pose writer and a wrench reader; it
# says "matched" once a wrench for its pose came back, then waits to be killed.
PEER = r"""
import os, sys, time
sys.path.insert(0, sys.argv[1])
import ros_types as rt
cfg = rt.LOOPBACK_CONFIG.replace("<Discovery>", "<Discovery><LeaseDuration>1 s</LeaseDuration>")
path = os.path.join(sys.argv[2], f"peer{os.getpid()}.xml")
open(path, "w").write(cfg)
os.environ["CYCLONEDDS_URI"] = "file://" + path
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
be = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10))
dp = DomainParticipant(0)
w = DataWriter(dp, Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=be)
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=be)
t0 = time.time()
while time.time() - t0 < 30:
    w.write(rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=1, nanosec=0), frame_id="world"), pose=rt.Pose(position=rt.Point(0.02, 0.02, 0.027))))
    if r.take(N=10):
        print("matched", flush=True)
        break
    time.sleep(0.01)
else:
    print("no wrench in 30 s", flush=True)
time.sleep(300)
"""

failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


stats_path = os.path.join(tempfile.mkdtemp(), "stats.json")
server = subprocess.Popen([palpate_bin.find(), "serve", "--scene", os.path.join(ROOT, "launch_configs/scenes/box_rig.yaml"), "--duration", str(DURATION), "--stats", stats_path], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
dp = DomainParticipant(0)
be = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
w = DataWriter(dp, Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=be)
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))
diag = DataReader(dp, Topic(dp, "rt/palpate/diagnostics", rt.DiagnosticArray), qos=Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10)))
state = {"k": 0, "kept": None, "wrenches": 0}


def pose():
    k = state["k"]
    state["k"] += 1
    return rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=4000 + k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id="world"), pose=rt.Pose(position=rt.Point(0.02, 0.02, 0.027)))


def stream(seconds, until=None):
    """The steady rig at 1 kHz for up to `seconds` (or until `until()`), reading the
    diagnostics as they come; returns whether `until` held."""
    start, n = time.time(), 0
    while time.time() - start < seconds:
        w.write(pose())
        state["wrenches"] += len(r.take(N=1000))
        if n % 50 == 0:
            for msg in diag.take(N=10):
                for st in msg.status:
                    v = {kv.key: kv.value for kv in st.values}.get("dds_lost_peers_kept")
                    if v is not None:
                        state["kept"] = int(v)
            if until and until():
                return True
        n += 1
        rt.wait_until(start + n * 1e-3)
    return False


try:
    ok = stream(20.0, lambda: state["wrenches"] > 100 and state["kept"] is not None)
    check(ok, f"the server answers the rig and reports dds_lost_peers_kept ({state['wrenches']} wrenches, kept {state['kept']})")
    check(state["kept"] == 0, f"no lost peer kept before any was lost: {state['kept']}")
    peer_dir = tempfile.mkdtemp()
    peers = [subprocess.Popen([sys.executable, "-c", PEER, HERE, peer_dir], stdout=subprocess.PIPE, text=True) for _ in range(PEERS)]
    said = []
    for p in peers:
        # Each peer's answer, while the rig goes on (a line comes within 30 s).
        line = [None]

        def got(p=p, line=line):
            line[0] = p.stdout.readline().strip()
            return True

        t = threading.Thread(target=got)
        t.start()
        stream(35.0, lambda: not t.is_alive())
        t.join(timeout=1)
        said.append(line[0])
    matched = sum(1 for s in said if s == "matched")
    check(matched == PEERS, f"{matched} of {PEERS} peers matched the server (a wrench back for their pose)")
    for p in peers:
        p.send_signal(signal.SIGKILL)
    for p in peers:
        p.wait()
    killed = time.time()
    before = state["wrenches"]
    ok = stream(40.0, lambda: state["kept"] is not None and state["kept"] >= PEERS)
    t_all = time.time() - killed
    check(ok, f"the {PEERS} killed peers are counted once their leases ran out: {state['kept']} after {t_all:.1f} s")
    stream(20.0)
    check(state["kept"] is not None and state["kept"] >= PEERS, f"still kept 20 s later, for their return: {state['kept']}")
    ok = stream(100.0 - (time.time() - killed), lambda: state["kept"] == 0)
    t_none = time.time() - killed
    check(ok, f"forgotten after the retention: {state['kept']} kept {t_none:.1f} s after the kill")
    check(state["wrenches"] - before > 10_000, f"the steady rig's wrenches kept coming ({state['wrenches'] - before} since the kill)")
finally:
    server.send_signal(signal.SIGINT)
    try:
        _, err = server.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        server.kill()
        _, err = server.communicate()
check(server.returncode == 0, f"the server ended cleanly (exit {server.returncode})")
if failures:
    sys.stderr.write((err or "")[-3000:])
    sys.exit(f"lost_peers: {len(failures)} check(s) failed")
print("lost_peers: all checks passed")
