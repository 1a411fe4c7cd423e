"""Rig run: can_bridge + observer + recorder in one namespace, on a real CAN bus.

    ros2 launch seca_ros seca_rig.launch.py interface:=socketcan channel:=can0 output:=out/rig

Runs until Ctrl-C (SIGINT to every node; the recorder closes its bag).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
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
    observer = Node(
        package="seca_ros", executable="observer", name="observer", namespace=namespace,
        output="screen", parameters=[params_file, {"use_sim_time": use_sim_time}],
    )
    recorder = Node(
        package="seca_ros", executable="recorder", name="recorder", namespace=namespace,
        output="screen",
        parameters=[params_file, {
            "output": ParameterValue(LaunchConfiguration("output"), value_type=str),
            "use_sim_time": use_sim_time,
        }],
    )
    # the Foxglove live view (live_view:=true): relays only what a client watches; a
    # viewer, so below the rig's nodes in CPU priority: it never delays the estimates
    live_view = Node(
        package="seca_ros", executable="live_view", name="live_view", namespace=namespace,
        output="screen", condition=IfCondition(LaunchConfiguration("live_view")),
        prefix="nice -n 10",
        parameters=[params_file, {
            "port": ParameterValue(LaunchConfiguration("live_port"), value_type=int),
            "use_sim_time": use_sim_time,
        }],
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
