"""Checks the command line that launch_configs/palpate.launch.py builds, without ROS 2.

ROS 2's `launch` package is not installed here, so this stands in for the few launch
classes the file uses (arguments with defaults, a configuration resolved against the
given values, a process with its command) and checks that every launch argument
reaches `palpate serve` as its option: --record, --duration and each --set included,
and that the binary's `serve --help` knows every option passed.

    python3 tests/interop/launch_args.py
"""
import importlib.util
import os
import subprocess
import sys
import types

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import palpate_bin  # noqa: E402


class LaunchDescription(list):
    pass


class DeclareLaunchArgument:
    def __init__(self, name, default_value="", description=""):
        self.name, self.default = name, default_value


class ExecuteProcess:
    def __init__(self, cmd, output):
        self.cmd = cmd


class OpaqueFunction:
    def __init__(self, function):
        self.function = function


class LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


launch = types.ModuleType("launch")
launch.LaunchDescription = LaunchDescription
for sub, names in {
    "actions": [DeclareLaunchArgument, ExecuteProcess, OpaqueFunction],
    "substitutions": [LaunchConfiguration],
}.items():
    m = types.ModuleType(f"launch.{sub}")
    for c in names:
        setattr(m, c.__name__, c)
    setattr(launch, sub, m)
    sys.modules[f"launch.{sub}"] = m
sys.modules["launch"] = launch

spec = importlib.util.spec_from_file_location("palpate_launch", os.path.join(ROOT, "launch_configs", "palpate.launch.py"))
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)


def command(**given):
    desc = mod.generate_launch_description()
    context = {a.name: a.default for a in desc if isinstance(a, DeclareLaunchArgument)}
    unknown = set(given) - set(context)
    assert not unknown, f"launch arguments not declared: {unknown}"
    context.update(given)
    (fn,) = [a for a in desc if isinstance(a, OpaqueFunction)]
    (proc,) = fn.function(context)
    return proc.cmd


base = command()
assert base[:4] == ["palpate", "serve", "--scene", "launch_configs/scenes/box_rig.yaml"], base
for opt in ("--record", "--duration", "--set", "--lan"):
    assert opt not in base, f"{opt} passed without being asked for: {base}"
full = command(record="s.mcap", duration="2.5", set="solver.substeps=2  material.young_modulus=6000", lan="true")
for pair in (["--record", "s.mcap"], ["--duration", "2.5"], ["--set", "solver.substeps=2"], ["--set", "material.young_modulus=6000"]):
    i = full.index(pair[0]) if pair[0] != "--set" else [k for k, v in enumerate(full) if v == "--set" and full[k + 1] == pair[1]][0]
    assert full[i : i + 2] == pair, (pair, full)
assert "--lan" in full, full

help_text = subprocess.run([palpate_bin.find(), "serve", "--help"], check=True, capture_output=True, text=True).stdout
for opt in {a for a in full if a.startswith("--")}:
    assert opt in help_text, f"the launch file passes {opt}, which `palpate serve --help` does not list"
print("launch file: every launch argument reaches palpate serve as its option")
