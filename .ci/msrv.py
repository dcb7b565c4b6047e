#!/usr/bin/env python3
"""Checks that Cargo.toml's rust-version is the real minimum of the locked build.

No older toolchain is installed here to try (`cargo +1.85 check`), so the minimum is
computed: the highest `rust-version` among the packages that the lock file resolves
for this platform (normal, build and dev dependencies: the tests build too). Palpate
cannot build with less than any one of them. Exits 1, naming the package, when
Cargo.toml states a different version.

    python3 .ci/msrv.py            # check
    python3 .ci/msrv.py --print    # print the computed minimum only
"""
import json
import subprocess
import sys


def version(v):
    """'1.90' -> (1, 90, 0)."""
    parts = [int(x) for x in v.split(".")]
    return tuple(parts + [0] * (3 - len(parts)))


def main():
    host = next(
        line.split(":", 1)[1].strip()
        for line in subprocess.run(["rustc", "-vV"], check=True, capture_output=True, text=True).stdout.splitlines()
        if line.startswith("host:")
    )
    meta = json.loads(
        subprocess.run(
            ["cargo", "metadata", "--format-version", "1", "--locked", "--filter-platform", host],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    )
    root = meta["resolve"]["root"]
    resolved = {n["id"] for n in meta["resolve"]["nodes"]}
    pkgs = {p["id"]: p for p in meta["packages"]}
    deps = [pkgs[i] for i in resolved if i != root and pkgs[i].get("rust_version")]
    if not deps:
        sys.exit("msrv: no dependency states a rust-version; nothing to compute")
    top = max(deps, key=lambda p: version(p["rust_version"]))
    need = top["rust_version"]
    if "--print" in sys.argv:
        print(need)
        return
    stated = pkgs[root].get("rust_version")
    if stated is None:
        sys.exit(f"msrv: Cargo.toml states no rust-version; the locked dependencies need {need} ({top['name']} {top['version']})")
    if version(stated) != version(need):
        sys.exit(
            f"msrv: Cargo.toml states rust-version = \"{stated}\", but the locked dependencies need {need} "
            f"({top['name']} {top['version']}): set rust-version = \"{need}\""
        )
    print(f"msrv: rust-version {stated} is the locked dependencies' minimum (set by {top['name']} {top['version']})")


if __name__ == "__main__":
    main()
