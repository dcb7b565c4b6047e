"""ROS 2 launch file: starts the Palpate server on a scene.

    ros2 launch launch_configs/palpate.launch.py scene:=launch_configs/scenes/box_rig.yaml rate:=1000
    ros2 launch launch_configs/palpate.launch.py record:=session.mcap duration:=30 \
        set:="solver.substeps=2 material.young_modulus=6000"

Arguments: scene (a scene file), rate (Hz), namespace, mesh_rate (Hz), lan (true to
open DDS beyond the loopback interface), record (an MCAP file to record the session
to; empty: no recording), duration (seconds, then stop; empty: until Ctrl-C), set
(scene overrides KEY=VALUE separated by spaces, each passed as --set), palpate (the
binary; default: on PATH, `cargo install --path .` puts it there).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration


def serve(context):
    """The `palpate serve` command line from the launch arguments."""
    arg = lambda name: LaunchConfiguration(name).perform(context).strip()  # noqa: E731
    cmd = [
        arg("palpate"), "serve",
        "--scene", arg("scene"),
        "--rate", arg("rate"),
        "--namespace", arg("namespace"),
        "--mesh-rate", arg("mesh_rate"),
    ]
    if arg("lan").lower() in ("true", "1", "yes"):
        cmd.append("--lan")
    if arg("record"):
        cmd += ["--record", arg("record")]
    if arg("duration"):
        cmd += ["--duration", arg("duration")]
    for kv in arg("set").split():
        cmd += ["--set", kv]
    return [ExecuteProcess(cmd=cmd, output="screen")]


def generate_launch_description():
    args = [
        DeclareLaunchArgument("scene", default_value="launch_configs/scenes/box_rig.yaml", description="scene file"),
        DeclareLaunchArgument("rate", default_value="1000", description="loop rate (Hz)"),
        DeclareLaunchArgument("namespace", default_value="/palpate", description="node and topic namespace"),
        DeclareLaunchArgument("mesh_rate", default_value="60", description="rate of mesh/state, mesh/marker, contacts (Hz)"),
        DeclareLaunchArgument("lan", default_value="false", description="open DDS to the LAN"),
        DeclareLaunchArgument("record", default_value="", description="record the session to this MCAP file"),
        DeclareLaunchArgument("duration", default_value="", description="stop after this many seconds"),
        DeclareLaunchArgument("set", default_value="", description="scene overrides KEY=VALUE, separated by spaces"),
        DeclareLaunchArgument("palpate", default_value="palpate", description="the palpate binary"),
    ]
    return LaunchDescription(args + [OpaqueFunction(function=serve)])
