"""The live view for Foxglove (issue 16, item 2), in `.ci/run`.

`palpate serve --scene box_demo --foxglove` (the default address, 127.0.0.1:8765)
runs the scripted probe pressing the block. An independent client (the `websockets`
package, speaking the Foxglove WebSocket protocol itself, no Foxglove code) checks
what Foxglove would see:

1. the handshake: the client offers `foxglove.sdk.v1` and `foxglove.websocket.v1`,
   as the Foxglove app and Lichtblick do; the SDK negotiates `foxglove.sdk.v1`, the
   name it has used since (at least) 0.12 for the same protocol (it refuses a client
   that offers only `foxglove.websocket.v1`, printed as a note); `serverInfo`, then the
   `advertise` of every viewer channel with encoding `cdr`, schema encoding
   `ros2msg` and the ROS 2 type Foxglove draws (Marker, MarkerArray, TFMessage,
   WrenchStamped, DiagnosticArray, Palpate's own mesh types);
2. `subscribe`, then binary message data (opcode 0x01: subscription id, log time,
   payload) on each subscribed channel;
3. each payload decoded as CDR against the *advertised* schema text, by two
   independent decoders (`mcap-ros2-support`'s dynamic decoder and `rosbags`);
4. the surface marker against the mesh: a TRIANGLE_LIST with one point per corner
   of each surface triangle of `mesh/topology` (sent to a subscriber on subscribe),
   all finite, equal to the node positions of the mesh state logged with it, and the
   topology sent to the late subscriber; the wrench pressing, diagnostics counting
   the live view's drops (`foxglove_dropped`);
5. a client that subscribes and then stops reading does not stop another client's
   stream, nor the server's end at Ctrl-C (exit 0, within 10 s).

Run inside a network namespace with loopback only (`unshare -n`, `ip link set lo
up`), as `.ci/run` does. Prints "foxglove: N passed, M failed".
"""
import asyncio
import json
import math
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time

import websockets
from mcap_ros2._dynamic import generate_dynamic
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
SCENE = os.path.join(ROOT, "launch_configs", "scenes", "box_demo.yaml")
URL = "ws://127.0.0.1:8765"
# What the Foxglove app offers; the Foxglove SDK's server speaks the first.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
DURATION = 120.0  # a bound: the test ends the server with Ctrl-C
EXPECTED = {
    "/palpate/mesh/marker": "visualization_msgs/msg/Marker",
    "/palpate/tools/markers": "visualization_msgs/msg/MarkerArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/palpate/tool/probe/wrench": "geometry_msgs/msg/WrenchStamped",
    "/palpate/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/palpate/mesh/state": "palpate_msgs/msg/DeformedMesh",
    "/palpate/mesh/topology": "palpate_msgs/msg/MeshTopology",
    "/palpate/contacts": "palpate_msgs/msg/ContactState",
}

failures, passed = [], []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    (passed if ok else failures).append(what)


def rosbags_decoder(name, text):
    """A rosbags CDR decoder of `name` from its ros2msg schema text (the advertised one)."""
    store = get_typestore(Stores.EMPTY)
    types = {}
    parts = text.split("\n" + "=" * 80 + "\n")
    types.update(get_types_from_msg(parts[0], name))
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        dep = head.removeprefix("MSG: ").strip()
        pkg, ty = dep.split("/")
        types.update(get_types_from_msg(body, f"{pkg}/msg/{ty}"))
    store.register(types)
    return lambda data: store.deserialize_cdr(data, name)


async def connect(deadline, subprotocols=SUBPROTOCOLS):
    while True:
        try:
            return await websockets.connect(URL, subprotocols=subprotocols, max_size=None, open_timeout=2)
        except (OSError, asyncio.TimeoutError):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def handshake(ws):
    """serverInfo, then the channels advertised (by topic)."""
    info, channels = None, {}
    end = time.monotonic() + 5
    while time.monotonic() < end and not (info and set(EXPECTED) <= set(channels)):
        try:
            m = await asyncio.wait_for(ws.recv(), 1)
        except asyncio.TimeoutError:
            continue
        if isinstance(m, bytes):
            continue
        m = json.loads(m)
        if m.get("op") == "serverInfo":
            info = m
        elif m.get("op") == "advertise":
            for c in m["channels"]:
                channels[c["topic"]] = c
    return info, channels


async def main():
    stats = os.path.join(tempfile.mkdtemp(), "stats.json")
    proc = subprocess.Popen(
        [BIN, "serve", "--scene", SCENE, "--foxglove", "--duration", str(DURATION), "--mesh-rate", "30", "--stats", stats],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    started = time.monotonic()
    try:
        ws = await connect(started + 30)
    except Exception as e:  # noqa: BLE001
        proc.kill()
        print(proc.communicate()[1])
        sys.exit(f"foxglove: no WebSocket server at {URL}: {e}")

    # 1. Handshake and advertisement.
    check(ws.subprotocol == "foxglove.sdk.v1", f"subprotocol negotiated: {ws.subprotocol}")
    try:
        old = await websockets.connect(URL, subprotocols=["foxglove.websocket.v1"], open_timeout=2)
        print(f"note: a client offering only foxglove.websocket.v1 is accepted ({old.subprotocol})", flush=True)
        await old.close()
    except websockets.exceptions.InvalidStatus as e:
        print(f"note: a client offering only foxglove.websocket.v1 is refused (HTTP {e.response.status_code}: {bytes(e.response.body or b'').decode(errors='replace')})", flush=True)
    info, channels = await handshake(ws)
    check(info is not None and info.get("name") == "palpate", f"serverInfo first (name {info and info.get('name')})")
    got = {t: (c.get("schemaName"), c.get("encoding"), c.get("schemaEncoding")) for t, c in channels.items()}
    want = {t: (ty, "cdr", "ros2msg") for t, ty in EXPECTED.items()}
    check(all(got.get(t) == w for t, w in want.items()), f"advertised: {len(channels)} channels, each viewer channel cdr with its ros2msg schema ({ {t: got.get(t) for t in EXPECTED} })")

    # 2. Subscribe to every advertised channel.
    sub_of = {}
    subs = []
    for i, t in enumerate(sorted(EXPECTED), start=1):
        if t in channels:
            sub_of[i] = t
            subs.append({"id": i, "channelId": channels[t]["id"]})
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    decode = {t: generate_dynamic(c["schemaName"], c["schema"])[c["schemaName"]] for t, c in channels.items() if t in EXPECTED}
    rb_decode = {t: rosbags_decoder(c["schemaName"], c["schema"]) for t, c in channels.items() if t in EXPECTED}

    # A second client that subscribes to everything and then never reads.
    stalled = await connect(time.monotonic() + 5)
    _, ch2 = await handshake(stalled)
    await stalled.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in enumerate(ch2.values(), 1)]}))
    stalled.transport.pause_reading()  # it reads nothing more: the server's socket fills

    raw = {t: [] for t in EXPECTED}  # (log time, payload)
    opcodes_ok, bad_sub = True, 0
    end = time.monotonic() + 6
    while time.monotonic() < end:
        try:
            m = await asyncio.wait_for(ws.recv(), 1)
        except asyncio.TimeoutError:
            continue
        if not isinstance(m, bytes):
            continue
        if m[0] != 0x01:
            opcodes_ok = False
            continue
        sub, stamp = struct.unpack_from("<IQ", m, 1)
        if sub not in sub_of:
            bad_sub += 1
            continue
        raw[sub_of[sub]].append((stamp, m[13:]))
    counts = {t: len(v) for t, v in raw.items()}
    check(opcodes_ok and bad_sub == 0 and all(counts[t] > 0 for t in EXPECTED), f"binary message data (opcode 0x01) on every subscription ({counts})")

    # 5, checked before the decoding takes its time: the stalled client has not
    # stopped this one.
    late = []
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        try:
            m = await asyncio.wait_for(ws.recv(), 1)
        except asyncio.TimeoutError:
            continue
        except websockets.exceptions.ConnectionClosed as e:
            print(f"the server closed the connection: {e}", flush=True)
            break
        if isinstance(m, bytes) and m[0] == 0x01:
            late.append(struct.unpack_from("<IQ", m, 1)[1])
    newest = max((s for v in raw.values() for s, _ in v), default=0)
    check(len(late) > 100 and min(late) >= newest - 10**9, f"another client that stopped reading does not stop this one ({len(late)} messages in 1.5 s more)")

    # 3. Decoding against the advertised schemas, by both decoders.
    dec = {t: [(s, decode[t](p)) for s, p in v] for t, v in raw.items()}
    rb_ok = True
    for t, v in raw.items():
        for _s, p in v[:3]:
            a, b = decode[t](p), rb_decode[t](p)
            if t == "/palpate/mesh/marker":
                rb_ok &= len(a.points) == len(b.points) and all(abs(x.z - y.z) < 1e-15 for x, y in zip(a.points, b.points))
            elif t == "/palpate/tool/probe/wrench":
                rb_ok &= a.wrench.force.z == b.wrench.force.z
    check(rb_ok, "rosbags decodes the same payloads against the advertised schemas alike")

    # 4. The marker against the mesh.
    topo = dec["/palpate/mesh/topology"][0][1] if dec["/palpate/mesh/topology"] else None
    tri = list(topo.surface_triangles) if topo else []
    check(topo is not None and len(tri) > 0 and len(tri) % 3 == 0, f"mesh/topology sent to the subscriber on subscribe ({len(tri) // 3} surface triangles)")
    states = dict(dec["/palpate/mesh/state"])
    worst, matched, shape_ok = 0.0, 0, True
    for stamp, m in dec["/palpate/mesh/marker"]:
        shape_ok &= m.type == 11 and m.header.frame_id == "world" and len(m.points) == len(tri) and len(m.colors) == len(tri)
        shape_ok &= all(math.isfinite(v) for p in m.points for v in (p.x, p.y, p.z))
        s = states.get(stamp)
        if s is None or not shape_ok:
            continue
        matched += 1
        for p, n in zip(m.points, tri):
            q = s.positions[3 * n : 3 * n + 3]
            worst = max(worst, abs(p.x - q[0]), abs(p.y - q[1]), abs(p.z - q[2]))
    n_markers = len(dec["/palpate/mesh/marker"])
    check(shape_ok and n_markers > 10, f"mesh/marker: {n_markers} TRIANGLE_LISTs in 'world', {len(tri) // 3} triangles each (one point and colour per corner), all finite")
    check(matched > 10 and worst < 1e-6, f"marker corners are the surface nodes of the mesh state logged with it ({matched} pairs, largest difference {worst:.1e} m)")
    fz = [w.wrench.force.z for _s, w in dec["/palpate/tool/probe/wrench"]]
    check(len(fz) > 100 and max(abs(f) for f in fz) > 0.01, f"wrenches every tick while the probe presses ({len(fz)}, largest |fz| {max(map(abs, fz), default=0):.4f} N)")
    tools = dec["/palpate/tools/markers"][-1][1]
    tf = dec["/tf"][-1][1]
    check(any(m.ns == "tools" for m in tools.markers) and any(x.child_frame_id == "probe" for x in tf.transforms), "tools/markers has the probe's shape, /tf its frame")
    keys = {kv.key: kv.value for _s, d in dec["/palpate/diagnostics"] for st in d.status for kv in st.values}
    check("foxglove_dropped" in keys and int(keys.get("foxglove_logged", "0")) > 0 and keys.get("foxglove_outbox_full", "").isdigit(),
          f"diagnostics count the live view's drops (foxglove_dropped = {keys.get('foxglove_dropped')}), the messages handed to the SDK (foxglove_logged = {keys.get('foxglove_logged')}) and the SDK's full-queue reports (foxglove_outbox_full = {keys.get('foxglove_outbox_full')})")

    try:
        await ws.close()
    except Exception:  # noqa: BLE001
        pass
    # Ctrl-C ends the server, the stalled client still connected.
    stop_at = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        _out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        _out, err = proc.communicate()
    try:
        st = json.load(open(stats))
    except (OSError, ValueError):
        st = {}
    took = time.monotonic() - stop_at
    check(proc.returncode == 0 and "foxglove_dropped" in st and took < 10, f"Ctrl-C ends serve with exit 0 in {took:.1f} s, a client that stopped reading still connected (exit {proc.returncode}; stats foxglove_dropped {st.get('foxglove_dropped')}, ticks {st.get('ticks')})")
    # The stalled client's queue in the SDK filled: the SDK dropped its oldest
    # messages and said so (it gives no count; see src/live.rs).
    check(isinstance(st.get("foxglove_outbox_full"), int) and st["foxglove_outbox_full"] >= 1 and st.get("foxglove_logged", 0) > 1000,
          f"the SDK's drops from the stalled client's full queue are reported (foxglove_outbox_full {st.get('foxglove_outbox_full')}, foxglove_logged {st.get('foxglove_logged')})")
    await stalled.close()
    if proc.returncode != 0:
        print(err)
    print(f"foxglove: served {len(channels)} channels; {sum(counts.values())} messages received in 6 s", flush=True)


asyncio.run(main())
print(f"foxglove: {len(passed)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
