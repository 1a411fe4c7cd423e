"""Rig run: can_bridge + observer + recorder in one namespace, on a real CAN bus.

    ros2 launch seca_ros seca_rig.launch.py interface:=socketcan channel:=can0 output:=out/rig

Runs until Ctrl-C (SIGINT to every node; the recorder closes its bag).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import (
    LaunchConfiguration,
    PathJoinSubstitution,
    PythonExpression,
    ThisLaunchFileDir,
)
from launch_ros.actions import Node
from launch_ros.descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    config = PathJoinSubstitution([FindPackageShare("seca_ros"), "config"])
    bridge = Node(
        package="seca_ros", executable="can_bridge", name="can_bridge", namespace=namespace,
        output="screen",
        parameters=[params_file, PathJoinSubstitution([config, "can_bridge.yaml"]), {
            "interface": ParameterValue(LaunchConfiguration("interface"), value_type=str),
            "channel": ParameterValue(LaunchConfiguration("channel"), value_type=str),
        }],
    )
    # a `seca calibrate` fragment as the observer's second parameter file; without one
    # the rig's file again (launch_ros takes no empty path), which changes nothing
    calibration = PythonExpression(["'", LaunchConfiguration("calibration_file"), "' or '",
                                    params_file, "'"])
    observer = Node(
        package="seca_ros", executable="observer", name="observer", namespace=namespace,
        output="screen",
        parameters=[params_file, calibration, {"use_sim_time": use_sim_time}],
    )
    recorder = Node(
        package="seca_ros", executable="recorder", name="recorder", namespace=namespace,
        output="screen",
        parameters=[params_file, {
            "output": ParameterValue(LaunchConfiguration("output"), value_type=str),
            "use_sim_time": use_sim_time,
        }],
    )
    # the Foxglove live view (live_view:=true), one launch file for the three rigs
    live_view = IncludeLaunchDescription(
        PythonLaunchDescriptionSource([ThisLaunchFileDir(), "/seca_live_view.launch.py"]),
        condition=IfCondition(LaunchConfiguration("live_view")),
        launch_arguments={"namespace": namespace, "params_file": params_file,
                          "use_sim_time": LaunchConfiguration("use_sim_time"),
                          "live_port": LaunchConfiguration("live_port")}.items(),
    )
    return LaunchDescription([
        DeclareLaunchArgument("interface", default_value="socketcan",
                              description="python-can interface (socketcan, pcan, kvaser, "
                                          "vector, slcan, virtual)"),
        DeclareLaunchArgument("channel", default_value="can0",
                              description="python-can channel of the motor controller's bus"),
        DeclareLaunchArgument("output", default_value="",
                              description="bag directory the recorder creates "
                                          "('' = rosbag2_<date-time>)"),
        DeclareLaunchArgument("namespace", default_value="seca",
                              description="namespace of all nodes and topics"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="observer and recorder on /clock (a rig has none: "
                                          "leave false)"),
        DeclareLaunchArgument("calibration_file", default_value="",
                              description="a seca calibrate fragment for the observer, "
                                          "on top of params_file ('' = none)"),
        DeclareLaunchArgument("params_file",
                              default_value=PathJoinSubstitution([config, "seca_params.yaml"]),
                              description="parameter file of all nodes"),
        DeclareLaunchArgument("live_view", default_value="false",
                              description="true: a live_view node (Foxglove WebSocket server) "
                                          "runs beside the others"),
        DeclareLaunchArgument("live_port", default_value="8765",
                              description="TCP port of the live view (ws://localhost:PORT)"),
        live_view,
        observer,
        recorder,
        bridge,
    ])
