"""One rig for tests/interop/security.py: a Cyclone DDS participant, secured by DDS
Security from an enclave of an SROS2 keystore (Cyclone's own builtin plugins) or
not at all, that streams box_rig's probe poses and reads its wrenches.

    python secure_peer.py --seconds S [--connect C] [--ready FILE] [--enclave DIR]
        [--x X] [--depth D] [--listen] [--plugins DIR] [--out FILE.json]

It first waits up to C seconds for a first wrench (sending poses above the block,
and writing FILE when it comes), then presses for S seconds.

Needs a Cyclone DDS Python binding whose C library has the security plugins
(Debian's libddsc0debian ships them as libdds_security_{auth,ac,crypto}.so; PyPI's
wheels do not): .ci/run builds `cyclonedds==0.10.2` against Debian's
cyclonedds-dev in a virtual environment of its own. Loopback only: interface
`lo`, no multicast, the peer 127.0.0.1. Writes what it did as JSON: poses sent,
wrenches taken, the largest |fz| seen, and whether its participant was made.
"""
import argparse
import json
import os
import sys
import sysconfig
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

ap = argparse.ArgumentParser()
ap.add_argument("--seconds", type=float, required=True, help="how long to press")
ap.add_argument("--connect", type=float, default=0.0, help="first wait up to this long for a first wrench")
ap.add_argument("--ready", help="write this file when the first wrench comes")
ap.add_argument("--enclave", help="the enclave folder; without it, no DDS Security")
ap.add_argument("--plugins", default=os.environ.get("PALPATE_SECURITY_PLUGINS") or f"/usr/lib/{sysconfig.get_config_var('MULTIARCH') or 'x86_64-linux-gnu'}/libddsc0debian",
                help="the folder of libdds_security_{auth,ac,crypto}.so (PALPATE_SECURITY_PLUGINS)")
ap.add_argument("--x", type=float, default=0.02, help="the probe's x (m)")
ap.add_argument("--depth", type=float, default=1e-3, help="how far the probe presses into the block (m)")
ap.add_argument("--listen", action="store_true", help="read wrenches only, send no pose")
ap.add_argument("--out")
a = ap.parse_args()

security = ""
if a.enclave:
    d, lib = os.path.abspath(a.enclave), a.plugins.rstrip("/")
    security = f"""<Security>
<Authentication><Library path="{lib}/libdds_security_auth.so" initFunction="init_authentication" finalizeFunction="finalize_authentication"/>
<IdentityCA>file:{d}/identity_ca.cert.pem</IdentityCA><IdentityCertificate>file:{d}/cert.pem</IdentityCertificate>
<PrivateKey>file:{d}/key.pem</PrivateKey></Authentication>
<AccessControl><Library path="{lib}/libdds_security_ac.so" initFunction="init_access_control" finalizeFunction="finalize_access_control"/>
<PermissionsCA>file:{d}/permissions_ca.cert.pem</PermissionsCA><Governance>file:{d}/governance.p7s</Governance>
<Permissions>file:{d}/permissions.p7s</Permissions></AccessControl>
<Cryptographic><Library path="{lib}/libdds_security_crypto.so" initFunction="init_crypto" finalizeFunction="finalize_crypto"/></Cryptographic>
</Security>"""
# PALPATE_PEER_TRACE=FILE: Cyclone's trace of discovery and security, for a failure.
trace = os.environ.get("PALPATE_PEER_TRACE")
trace = f"<Tracing><Verbosity>finer</Verbosity><OutputFile>{trace}.{os.getpid()}</OutputFile></Tracing>" if trace else ""
cfg = f"""<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex></Discovery>
{security}{trace}</Domain></CycloneDDS>"""
f = tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False)
f.write(cfg)
f.close()
os.environ["CYCLONEDDS_URI"] = "file://" + f.name

import ros_types as rt  # noqa: E402
from cyclonedds.core import DDSException, Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

out = {"participant": False, "sent": 0, "wrenches": 0, "max_abs_fz": 0.0, "error": None, "connect_s": None}


def finish():
    os.unlink(f.name)
    text = json.dumps(out)
    if a.out:
        with open(a.out, "w") as g:
            g.write(text)
    print(text, flush=True)


try:
    dp = DomainParticipant(0)
except DDSException as e:
    out["error"] = str(e)
    finish()
    sys.exit(0)
out["participant"] = True
w = DataWriter(dp, Topic(dp, "rt/palpate/tool/probe/pose", rt.PoseStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
r = DataReader(dp, Topic(dp, "rt/palpate/tool/probe/wrench", rt.WrenchStamped), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000)))
k = 0


def send(depth):
    global k
    sec, ns = 5000 + k // 1000, (k % 1000) * 1_000_000
    # box_rig: the block's top at z = 0.025, the ball's radius 3 mm.
    w.write(rt.PoseStamped(header=rt.Header(stamp=rt.Time(sec=sec, nanosec=ns), frame_id="world"), pose=rt.Pose(position=rt.Point(a.x, 0.02, 0.028 - depth))))
    out["sent"] += 1
    k += 1


def take():
    n = 0
    for s in r.take(N=1000):
        n += 1
        out["max_abs_fz"] = max(out["max_abs_fz"], abs(s.wrench.force.z))
    out["wrenches"] += n
    return n


# Until the first wrench: authentication, key exchange and matching (the poses,
# 1 mm above the block, touch nothing).
t0 = time.time()
while time.time() - t0 < a.connect and out["wrenches"] == 0:
    if not a.listen:
        send(-1e-3)
    take()
    time.sleep(0.001)
if out["wrenches"] > 0:
    out["connect_s"] = round(time.time() - t0, 3)
    if a.ready:
        with open(a.ready, "w") as g:
            g.write("ready")
start = time.time()
while time.time() - start < a.seconds:
    if not a.listen:
        send(min((time.time() - start) / 0.5, 1.0) * a.depth)
    take()
    time.sleep(0.001)
finish()
