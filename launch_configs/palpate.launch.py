"""ROS 2 launch file: starts the Palpate server on a scene.

    ros2 launch launch_configs/palpate.launch.py scene:=launch_configs/scenes/box_rig.yaml rate:=1000

Arguments: scene (a scene file), rate (Hz), namespace, mesh_rate (Hz), lan (true to
open DDS beyond the loopback interface), palpate (the binary; default: on PATH).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration


def generate_launch_description():
    args = [
        DeclareLaunchArgument("scene", default_value="launch_configs/scenes/box_rig.yaml", description="scene file"),
        DeclareLaunchArgument("rate", default_value="1000", description="loop rate (Hz)"),
        DeclareLaunchArgument("namespace", default_value="/palpate", description="node and topic namespace"),
        DeclareLaunchArgument("mesh_rate", default_value="60", description="rate of mesh/state, mesh/marker, contacts (Hz)"),
        DeclareLaunchArgument("lan", default_value="false", description="open DDS to the LAN"),
        DeclareLaunchArgument("palpate", default_value="palpate", description="the palpate binary"),
    ]
    cmd = [
        LaunchConfiguration("palpate"), "serve",
        "--scene", LaunchConfiguration("scene"),
        "--rate", LaunchConfiguration("rate"),
        "--namespace", LaunchConfiguration("namespace"),
        "--mesh-rate", LaunchConfiguration("mesh_rate"),
    ]
    lan = ExecuteProcess(cmd=cmd + ["--lan"], output="screen", condition=IfCondition(LaunchConfiguration("lan")))
    local = ExecuteProcess(cmd=cmd, output="screen", condition=UnlessCondition(LaunchConfiguration("lan")))
    return LaunchDescription(args + [local, lan])
