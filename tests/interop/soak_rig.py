"""The peers of `palpate bench soak` (issue 15, item 3): independent Cyclone DDS
clients around a running `palpate serve`, on loopback only.

`palpate bench soak` starts the server and then this script; run by hand it needs a
server already serving `launch_configs/scenes/box_8_probes.yaml` in the same domain:

    python3 tests/interop/soak_rig.py --domain 100 --seconds 120 --pid PID \
        --samples samples.jsonl --summary rig.json

What it does for `--seconds`, once every probe's first wrench has come back:
- eight publishers, one DomainParticipant each (as eight devices would be), stream
  the poses of `probe0`..`probe7` at 1 kHz, each pressing 0 to 1.5 mm into the block
  and back every 4 s, phases apart; each pose has a stamp of its own;
- eight wrench readers count what comes back;
- a service client (its own participant) calls `pause` true, then false half a
  second later, every 5 s, and `reset` every 30 s, once each as rclpy would;
- a subscriber comes and goes: every 10 s a new participant reads `mesh/state` and
  `coupling` for 4 s, then leaves (`--visit-period`, `--visit-length`);
- once a second a line goes to `--samples` (JSON): the server's RSS and peak RSS
  (from /proc/PID/status), the last diagnostics it published (deadline misses, stalls,
  drops, ...), and this side's counts.
At the end `--summary` gets this side's totals (poses sent, wrenches received per
probe, service calls made and answered, the subscriber's visits and messages).
Exits 0 whenever it ran; the judging is the bench's and the CI check's.
"""
import argparse
import json
import math
import os
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import ros_types as rt  # noqa: E402

rt.use_loopback_config()
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
ap.add_argument("--domain", type=int, default=0)
ap.add_argument("--namespace", default="palpate", help="the server's namespace, without its leading slash")
ap.add_argument("--tools", type=int, default=8, help="probes probe0..probe<N-1>")
ap.add_argument("--seconds", type=float, required=True)
ap.add_argument("--pid", type=int, required=True, help="the server's process, for its RSS")
ap.add_argument("--samples", required=True)
ap.add_argument("--summary", required=True)
ap.add_argument("--no-services", action="store_true", help="leave the service calls out (to tell costs apart)")
ap.add_argument("--no-visits", action="store_true", help="leave the coming-and-going subscriber out")
ap.add_argument("--visit-period", type=float, default=10.0, help="seconds between the subscriber's visits (10; less, to see a cost a visit sooner)")
ap.add_argument("--visit-length", type=float, default=4.0, help="seconds each visit reads (4; under --visit-period)")
args = ap.parse_args()
ns = args.namespace.strip("/")
best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
reliable = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(1))
TOP = 0.02
R = 0.003
# Probe k on a 4 x 2 grid over the 40 x 40 mm block.
SPOTS = [(0.005 + 0.01 * (k % 4), 0.012 + 0.016 * (k // 4 % 2)) for k in range(args.tools)]


# At 8 kHz the binding's own (de)serialisation in Python would use most of a core:
# poses are written pre-packed and wrenches counted undecoded (ros_types.RawWriter,
# take_count).


class Device:
    """One streamed probe: its own participant, pose writer and wrench reader."""

    def __init__(self, k):
        self.name = f"probe{k}"
        self.k = k
        self.dp = DomainParticipant(args.domain)
        self.w = DataWriter(self.dp, Topic(self.dp, f"rt/{ns}/tool/{self.name}/pose", rt.PoseStamped), qos=best_effort)
        self.r = DataReader(self.dp, Topic(self.dp, f"rt/{ns}/tool/{self.name}/wrench", rt.WrenchStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))
        self.raw = rt.RawWriter(self.w)
        self.sent = 0
        self.got = 0

    def send(self, t):
        x, y = SPOTS[self.k]
        depth = 0.75e-3 * (1.0 - math.cos(2.0 * math.pi * (t / 4.0 + self.k / 8.0)))
        n = self.sent
        self.raw.write(1000 + n // 1000, (n % 1000) * 1_000_000, x, y, TOP + R - depth)
        self.sent += 1

    def take(self):
        self.got += rt.take_count(self.r)


devices = [Device(k) for k in range(args.tools)]
# Discovery: every probe's first wrench back (the server answers each streamed tool
# every tick once it has a pose).
t0 = time.time()
seen = set()
while time.time() - t0 < 30 and len(seen) < len(devices):
    for d in devices:
        d.send(0.0)
        got = d.got
        d.take()
        if d.got > got:
            seen.add(d.k)
    time.sleep(0.002)
if len(seen) < len(devices):
    sys.exit(f"soak rig: only {len(seen)} of {len(devices)} probes got a wrench back in 30 s: is the server serving box_8_probes in domain {args.domain}?")
# The counts go on from discovery's poses: every pose sent is one the recording
# may hold.

stop = threading.Event()
lock = threading.Lock()
calls = {"pause": 0, "unpause": 0, "reset": 0, "answered": 0, "unanswered": []}
visits = []
subscriber = {"active": 0}


def services():
    dp = DomainParticipant(args.domain)
    pause = rt.ServiceClient(dp, f"{ns}/pause", rt.SetBool_Request, rt.SetBool_Response, reliable, [7, 7, 7, 7, 0, 0, 0, 1])
    reset = rt.ServiceClient(dp, f"{ns}/reset", rt.Trigger_Request, rt.Trigger_Response, reliable, [7, 7, 7, 7, 0, 0, 0, 2])
    start, n = time.time(), 0
    while not stop.is_set():
        n += 1
        stop.wait(max(0.0, start + 5.0 * n - time.time()))
        if stop.is_set():
            break
        todo = [("pause", pause, rt.SetBool_Request(data=True)), ("unpause", pause, rt.SetBool_Request(data=False))]
        if n % 6 == 0:
            todo.append(("reset", reset, rt.Trigger_Request()))
        for what, client, req in todo:
            resp = client.call(req, seconds=8)
            with lock:
                calls[what] += 1
                if resp is not None and resp.success:
                    calls["answered"] += 1
                else:
                    calls["unanswered"].append(f"{what} at {time.time() - start:.1f} s")
            if what == "pause":
                time.sleep(0.5)


def comes_and_goes():
    start, n = time.time(), 0
    while not stop.is_set():
        n += 1
        stop.wait(max(0.0, start + args.visit_period * n - (args.visit_period - args.visit_length) - time.time()))
        if stop.is_set():
            break
        dp = DomainParticipant(args.domain)
        rs = DataReader(dp, Topic(dp, f"rt/{ns}/mesh/state", rt.DeformedMesh), qos=reliable)
        rc = DataReader(dp, Topic(dp, f"rt/{ns}/coupling", rt.CouplingState), qos=reliable)
        with lock:
            subscriber["active"] = 1
        got_s = got_c = 0
        t = time.time()
        while time.time() - t < args.visit_length and not stop.is_set():
            got_s += len(rs.take(N=100))
            got_c += len(rc.take(N=100))
            time.sleep(0.05)
        with lock:
            visits.append({"at_s": round(t - start, 1), "mesh_state": got_s, "coupling": got_c})
            subscriber["active"] = 0
        del rs, rc, dp


def rss_kb():
    out = {}
    try:
        with open(f"/proc/{args.pid}/status") as f:
            for line in f:
                if line.startswith(("VmRSS:", "VmHWM:", "RssAnon:", "RssFile:")):
                    out[line.split(":")[0]] = int(line.split()[1])
    except OSError:
        pass
    return out


def sampler():
    dp = DomainParticipant(args.domain)
    rd = DataReader(dp, Topic(dp, f"rt/{ns}/diagnostics", rt.DiagnosticArray), qos=Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10)))
    start, n, last = time.time(), 0, {}
    with open(args.samples, "w") as out:
        while not stop.is_set():
            n += 1
            stop.wait(max(0.0, start + n - time.time()))
            for msg in rd.take(N=10):
                for st in msg.status:
                    last = {kv.key: kv.value for kv in st.values}
            mem = rss_kb()
            with lock:
                line = {
                    "t_s": round(time.time() - start, 3),
                    "rss_kb": mem.get("VmRSS"),
                    "hwm_kb": mem.get("VmHWM"),
                    "anon_kb": mem.get("RssAnon"),
                    "file_kb": mem.get("RssFile"),
                    "poses_sent": sum(d.sent for d in devices),
                    "wrenches_received": sum(d.got for d in devices),
                    "subscriber_active": subscriber["active"],
                    "diagnostics": last,
                }
            out.write(json.dumps(line) + "\n")
            out.flush()


parts = [sampler] + ([] if args.no_services else [services]) + ([] if args.no_visits else [comes_and_goes])
threads = [threading.Thread(target=f, daemon=True) for f in parts]
for th in threads:
    th.start()
start, tick = time.time(), 0
while True:
    now = time.time() - start
    if now >= args.seconds:
        break
    for d in devices:
        d.send(now)
    for d in devices:
        d.take()
    tick += 1
    rt.wait_until(start + tick * 1e-3)
stop.set()
for th in threads:
    th.join(timeout=20)
for d in devices:
    d.take()
summary = {
    "seconds": args.seconds,
    "tools": len(devices),
    "poses_sent": {d.name: d.sent for d in devices},
    "wrenches_received": {d.name: d.got for d in devices},
    "service_calls": {k: calls[k] for k in ("pause", "unpause", "reset")},
    "service_answered": calls["answered"],
    "service_unanswered": calls["unanswered"],
    "subscriber_visits": visits,
}
with open(args.summary, "w") as f:
    json.dump(summary, f, indent=1)
print(json.dumps({"poses_sent": sum(summary["poses_sent"].values()), "wrenches_received": sum(summary["wrenches_received"].values()), "service_answered": calls["answered"], "visits": len(visits)}))
