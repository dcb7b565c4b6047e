"""`palpate serve --security-enclave` against independent Cyclone DDS peers, with a
capture of the loopback traffic, in `.ci/run` (run it inside `unshare -n` after
`ip link set lo up`: it reads every packet on `lo`, which needs its own network
namespace and the right to open a raw socket there).

    PALPATE_SECURE_PYTHON=VENV/bin/python python3 tests/interop/security.py

The peers (`secure_peer.py`) run on a Cyclone DDS whose C library has the DDS
Security plugins (PALPATE_SECURE_PYTHON: a Python with `cyclonedds` built against
Debian's libddsc0debian; .ci/run makes one). make_keystore.sh makes two keystores
with openssl: the test's own (enclaves /palpate and /rig, one CA) and a rogue one
(an enclave /rig under another CA). Checks, as counts:

1. Secure: the server with the enclave /palpate; a peer with the enclave /rig
   (authenticated by Cyclone's plugins, permissions checked, data encrypted)
   presses the block and is answered with a force. Over that window the capture
   holds none of the three, and the RTPS messages between the two carry
   SRTPS_PREFIX (the governance signs every message).
2. Refused: while the secure rig only listens, a peer without security and a peer
   whose identity comes from the rogue CA press deeper for 3 s. Neither gets a
   wrench; the listener's wrenches stay near zero (their poses never moved the
   tool); the server received no more poses than the secure rig sent.
3. Control, no security anywhere (after the secure server is gone): a plain peer's
   poses are answered, and the capture holds the pose topic's name, its type and
   the pose's x in plaintext (so the capture would see them if security leaked
   them).
"""
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
PEER_PY = os.environ.get("PALPATE_SECURE_PYTHON")
if not PEER_PY or not os.access(PEER_PY, os.X_OK):
    sys.exit("security.py: set PALPATE_SECURE_PYTHON to a Python whose cyclonedds has the DDS Security plugins (.ci/run makes one: see its 'DDS Security' step)")
SCENE = os.path.join(ROOT, "launch_configs/scenes/box_rig.yaml")
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


class Capture:
    """Every UDP payload seen on `lo`, in the buffer `into` names (None: dropped)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
        self.sock.bind(("lo", 0))
        self.sock.settimeout(0.2)
        self.buffers = {}
        self.into = None
        self.stop = False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        while not self.stop:
            try:
                frame = self.sock.recv(65600)
            except socket.timeout:
                continue
            # Ethernet (14 bytes, all zero on lo), IPv4, UDP.
            if len(frame) < 42 or frame[12:14] != b"\x08\x00" or frame[23] != 17:
                continue
            ihl = (frame[14] & 0x0F) * 4
            udp = frame[14 + ihl :]
            if self.into is not None:
                self.buffers.setdefault(self.into, []).append(udp[8:])

    def payloads(self, name):
        return self.buffers.get(name, [])

    def close(self):
        self.stop = True
        self.thread.join()
        self.sock.close()


def peer(tmp, name, seconds, **kw):
    out = os.path.join(tmp, name + ".json")
    cmd = [PEER_PY, os.path.join(HERE, "secure_peer.py"), "--seconds", str(seconds), "--out", out]
    for k, v in kw.items():
        if v is True:
            cmd.append("--" + k)
        elif v is not None:
            cmd += ["--" + k, str(v)]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True), out


def result(p, out, what):
    _, err = p.communicate(timeout=60)
    try:
        with open(out) as f:
            return json.load(f)
    except (OSError, ValueError):
        sys.exit(f"{what}: no result (exit {p.returncode}): {err[-2000:]}")


def serve(tmp, name, enclave=None):
    """The server, until finish_server stops it (SIGINT, as Ctrl-C; at most 150 s: three tries each of the rig and the listener fit)."""
    stats = os.path.join(tmp, name + "_stats.json")
    cmd = [BIN, "serve", "--scene", SCENE, "--duration", "150", "--stats", stats]
    if enclave:
        cmd += ["--security-enclave", enclave]
    # Its stderr goes to a file: a pipe read only at the end holds 64 KiB, less than
    # a secure server's RustDDS errors (palpate::console keeps the server running
    # past a full pipe, tests/interop/stderr_unread.py, but drops what does not fit).
    log = open(os.path.join(tmp, name + "_stderr.txt"), "w+")
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log, text=True)
    p.log = log
    return p, stats


def finish_server(p, stats, what):
    p.send_signal(signal.SIGINT)
    p.wait(timeout=60)
    p.log.seek(0)
    err = p.log.read()
    p.log.close()
    if p.returncode != 0:
        sys.exit(f"{what}: palpate serve exited {p.returncode}: {err[-3000:]}")
    with open(stats) as f:
        return json.load(f), err


def contains(payloads, needle):
    return sum(1 for b in payloads if needle in b)


tmp = tempfile.mkdtemp(prefix="palpate-security-")
ks, rogue = os.path.join(tmp, "keystore"), os.path.join(tmp, "rogue")
for store, enclaves in ((ks, ["/palpate", "/rig"]), (rogue, ["/rig"])):
    subprocess.run(["bash", os.path.join(HERE, "make_keystore.sh"), store] + enclaves, check=True, stdout=subprocess.DEVNULL)
TOPIC = b"rt/palpate/tool/probe/pose"
TYPE = b"geometry_msgs::msg::dds_::PoseStamped_"
cap = Capture()

# 1. Secure.
X1 = 0.0198765432
server, stats = serve(tmp, "secure", enclave=os.path.join(ks, "enclaves", "palpate"))
time.sleep(1.0)
# On a loaded machine a secure peer has been seen to authenticate and never match
# (README, "DDS Security"; vendor/README.md, the key exchange repeats). The rig
# then starts again, as a new participant, at most twice; the attempts are reported.
attempts = []
for attempt in range(3):
    cap.into = f"secure{attempt}"
    p, out = peer(tmp, f"rig{attempt}", 4.0, x=X1, connect=8, enclave=os.path.join(ks, "enclaves", "rig"))
    rig = result(p, out, "the secure rig")
    cap.into = None
    attempts.append(rig["connect_s"])
    if rig["wrenches"] > 0:
        break
secure = cap.payloads(f"secure{len(attempts) - 1}")
check(rig["participant"], f"secure: Cyclone DDS made the rig's participant with the keystore's /rig enclave ({rig['error']})")
check(rig["wrenches"] > 100 and rig["max_abs_fz"] > 0.01,
      f"secure: the authenticated rig's poses are answered over encrypted DDS ({rig['wrenches']} wrenches for {rig['sent']} poses, |fz| up to {rig['max_abs_fz']:.3f} N; first wrench after {rig['connect_s']} s; attempts: {attempts})")
leaks = {"topic name": contains(secure, TOPIC), "type name": contains(secure, TYPE), "pose's x": contains(secure, struct.pack("<d", X1))}
check(len(secure) > 1000 and not any(leaks.values()),
      f"secure: none of the topic name, the type name and the pose's x in the {len(secure)} datagrams captured ({leaks})")
rtps = [b for b in secure if b[:4] == b"RTPS" and len(b) > 20]
srtps = sum(1 for b in rtps if b[20] == 0x33)
check(len(rtps) > 0 and srtps >= 0.9 * len(rtps),
      f"secure: {srtps} of {len(rtps)} RTPS messages are protected whole (SRTPS_PREFIX; the rest are the participant announcements DDS Security leaves plain)")

# 2. Refused: a peer without security and one from another CA, while the rig listens.
# The listener must be matched before the two peers start, or the check below would
# hold for a listener that hears nothing; like the rig, it starts again as a new
# participant when it has not matched in 8 s, at most twice.
listener_attempts = []
for attempt in range(3):
    ready = os.path.join(tmp, f"listener{attempt}.ready")
    lp, lout = peer(tmp, f"listener{attempt}", 5.0, listen=True, connect=8, ready=ready, enclave=os.path.join(ks, "enclaves", "rig"))
    t = time.time()
    while not os.path.exists(ready) and lp.poll() is None and time.time() - t < 20:
        time.sleep(0.05)
    if os.path.exists(ready):
        listener_attempts.append(round(time.time() - t, 3))
        break
    listener_attempts.append(None)
    if attempt < 2:
        result(lp, lout, "the listener")
up, uout = peer(tmp, "plain", 3.0, depth=2e-3)
rp, rout = peer(tmp, "rogue", 3.0, depth=2e-3, enclave=os.path.join(rogue, "enclaves", "rig"))
plain, rog = result(up, uout, "the unauthenticated peer"), result(rp, rout, "the rogue peer")
listener = result(lp, lout, "the listener")
st, err = finish_server(server, stats, "secure")
if os.environ.get("PALPATE_SECURITY_LOG"):
    with open(os.environ["PALPATE_SECURITY_LOG"], "w") as f:
        f.write(err)
check(plain["sent"] > 1000 and plain["wrenches"] == 0, f"refused: the peer without security sent {plain['sent']} poses and got {plain['wrenches']} wrenches")
check(rog["sent"] > 1000 and rog["wrenches"] == 0, f"refused: the peer of another CA sent {rog['sent']} poses and got {rog['wrenches']} wrenches (participant made: {rog['participant']})")
check(listener["wrenches"] > 100 and listener["max_abs_fz"] < 0.002,
      f"refused: their poses never moved the tool ({listener['wrenches']} wrenches to the secure listener, connected after {listener['connect_s']} s, attempts: {listener_attempts}, |fz| at most {listener['max_abs_fz']:.4f} N)")
check(0 < st["poses_received"] <= rig["sent"], f"refused: the server received {st['poses_received']} poses, at most the secure rig's {rig['sent']}")
check(st.get("dds_security", "").endswith("enclaves/palpate"), f"the server's statistics name its enclave ({st.get('dds_security')})")
# 3. Control, after the secure server: no security.
X0 = 0.0201234567
server, stats = serve(tmp, "control")
time.sleep(1.0)
cap.into = "control"
p, out = peer(tmp, "control", 3.0, x=X0, connect=15)
r = result(p, out, "the control peer")
cap.into = None
st, _ = finish_server(server, stats, "control")
control = cap.payloads("control")
check(r["wrenches"] > 100 and r["max_abs_fz"] > 0.01, f"control: a plain peer's poses are answered ({r['wrenches']} wrenches, |fz| up to {r['max_abs_fz']:.3f} N)")
check(contains(control, TOPIC) > 0 and contains(control, TYPE) > 0 and contains(control, struct.pack("<d", X0)) > 0,
      f"control: the capture ({len(control)} datagrams) holds the topic name ({contains(control, TOPIC)}), the type ({contains(control, TYPE)}) and the pose's x ({contains(control, struct.pack('<d', X0))}) in plaintext")

cap.close()
shutil.rmtree(tmp, ignore_errors=True)
if failures:
    print(f"security: {len(failures)} failed", flush=True)
    sys.exit(1)
print("security: all checks passed", flush=True)
