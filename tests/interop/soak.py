"""The 2-minute soak in CI (issue 15, item 3): `palpate bench soak --minutes 2`, then
its report judged (loopback only; run it inside `unshare -n` after `ip link set lo up`).

The bench serves box_8_probes with recording on while independent Cyclone DDS peers
stream eight probes at 1 kHz, call pause and reset every few seconds and bring a
subscriber and take it away (tests/interop/soak_rig.py). Checks, as counts and
memory (no timing is asserted):
- the heap the server holds (its least value in use over the last 30 s, against
  30 s to 60 s) grew by at most 5 % (the recording's chunk index, which the MCAP
  writer used to keep in memory at about 1.1 KB a chunk, 10 chunks a second, is
  spilled to a file: vendor/README.md), and its resident size (medians without the
  visiting subscriber, the same windows) by at most 5 % (+0.49 % in CI with
  jemalloc, the binary's allocator; glibc's arenas fragmented and climbed towards
  a plateau, and the bound was 15 %); the hour-long bench is where the 1 % is
  measured;
- every input the recorder queued is in the file, and the replay reruns the session
  and matches every output bit for bit, reading the file as it goes: the bench's
  peak resident size after it is under half the recording's size;
- the loop ran at least 90 % of its ticks, and at most 1 % of them missed for its own
  work (misses after a stall of the machine apart, as dds_faults.py counts them);
- every service call was answered, the subscriber got mesh states on every visit,
  at least 95 % of the poses sent reached the recording (before RustDDS's liveness
  fix, vendor/README.md, two of the eight rigs expired and 16 to 20 % were lost),
  no output was dropped.
Usage: python3 tests/interop/soak.py [OUT_DIR] [MINUTES]
"""
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import palpate_bin  # noqa: E402

BIN = palpate_bin.find()
out = sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp()
minutes = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
env = dict(os.environ, PALPATE_PYTHON=sys.executable)
run = subprocess.run([BIN, "bench", "soak", "--minutes", str(minutes), "--out", out], env=env, capture_output=True, text=True, timeout=60 * minutes + 600)
print(run.stdout)
if run.returncode != 0:
    print(run.stderr[-3000:])
    sys.exit(f"palpate bench soak failed ({run.returncode})")
r = json.load(open(os.path.join(out, "soak.json")))
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


# Every chunk is in the summary's index (written from the spill file at the end).
from mcap.reader import make_reader  # noqa: E402

with open(os.path.join(out, "soak.mcap"), "rb") as f:
    summary = make_reader(f).get_summary()
chunks = len(summary.chunk_indexes)
check(chunks > 0 and chunks == summary.statistics.chunk_count, f"the recording's index: {chunks} chunk indexes, {summary.statistics.chunk_count} chunks")
grown = r["heap_mb_end"] - r["heap_mb_baseline"]
check(grown <= 0.05 * r["heap_mb_baseline"], f"memory held: heap in use at least {r['heap_mb_baseline']:.2f} MB after start-up, {r['heap_mb_end']:.2f} MB at the end ({r['heap_growth_pct']:+.2f} %); allowed 5 %")
check(r["rss_growth_pct"] <= 5.0, f"resident memory: {r['rss_mb_baseline']:.2f} MB after start-up, {r['rss_mb_end']:.2f} MB at the end ({r['rss_growth_pct']:+.2f} %; peak {r['rss_mb_peak_after']:.1f} MB)")
check(r["inputs_lost"] == 0 and r["inputs_queued"] > 0, f"no input lost: {r['inputs_queued']} queued, {r['inputs_recorded']} in the file")
check(r["replay_divergence"] is None and r["replay_compared"] > 0 and r["replay_ticks"] >= 0.9 * r["ticks"], f"the replay verifies: {r['replay_ticks']} ticks, {r['replay_compared']} outputs compared ({r['replay_divergence']})")
check(0 < r["replay_hwm_mb"] < 0.5 * r["recording_bytes"] / 2**20, f"the replay reads as it goes: the bench's peak RSS {r['replay_hwm_mb']:.0f} MB, the recording {r['recording_bytes'] / 2**20:.0f} MB")
own = r["deadline_misses"] - r["deadline_misses_stalled"]
check(r["ticks"] >= 0.9 * 60_000 * minutes and own <= 0.01 * r["ticks"], f"the loop kept its rate: {r['ticks']} ticks, {r['deadline_misses']} misses, {own} not after a stall")
check(r["service_calls"] > 0 and r["service_answered"] == r["service_calls"], f"services: {r['service_answered']} of {r['service_calls']} calls answered")
check(r["subscriber_visits"] >= int(minutes * 6) - 1 and r["subscriber_min_mesh_state"] > 0, f"the subscriber came {r['subscriber_visits']} times, at least {r['subscriber_min_mesh_state']} mesh states each")
check(r["poses_recorded"] >= 0.95 * r["poses_sent"] and r["poses_sent"] >= 0.5 * 8 * 60_000 * minutes, f"poses: {r['poses_sent']} sent, {r['poses_recorded']} recorded")
check(r["outputs_dropped"] == 0 and r["recording_error"] is None, f"outputs: {r['outputs_dropped']} dropped, recording error {r['recording_error']}")
if failures:
    sys.exit(1)
print("soak: all checks passed")
