"""Where the release build of `palpate` is, for the interop scripts.

`PALPATE_BIN` when set; otherwise `<target directory>/release/palpate`, the target
directory as cargo reports it (`cargo metadata`), so `CARGO_TARGET_DIR` and
`build.target-dir` are honoured. Build it first: `cargo build --release`.
"""
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def target_dir():
    """The target directory cargo uses for this package."""
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps", "--manifest-path", os.path.join(ROOT, "Cargo.toml")],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out)["target_directory"]


def find():
    """The path of the palpate binary; exits with the reason when there is none."""
    path = os.environ.get("PALPATE_BIN") or os.path.join(target_dir(), "release", "palpate")
    if not os.access(path, os.X_OK):
        how = "PALPATE_BIN" if os.environ.get("PALPATE_BIN") else "cargo metadata's target directory"
        sys.exit(f"no palpate binary at {path} (from {how}): run `cargo build --release` first or set PALPATE_BIN")
    return path
