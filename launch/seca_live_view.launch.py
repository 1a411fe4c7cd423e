"""The Foxglove live view of a rig: one live_view node, shared by the three rig launch files.

    ros2 launch seca_ros seca_live_view.launch.py namespace:=seca live_port:=8765

seca_hil, seca_rig and seca_replay include it with ``live_view:=true``; alone, it
watches a rig that runs already. It relays only what a client watches, at the rig's own
CPU priority: a niced relay falls behind, and its reliable subscriptions then make the rig's
publishers retransmit (docs/live_view.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    live_view = Node(
        package="seca_ros", executable="live_view", name="live_view",
        namespace=LaunchConfiguration("namespace"), output="screen",
        parameters=[LaunchConfiguration("params_file"), {
            "port": ParameterValue(LaunchConfiguration("live_port"), value_type=int),
            "use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"),
                                           value_type=bool),
        }],
    )
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="seca",
                              description="namespace of the rig's nodes and topics"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="true: the view's time is the rig's /clock"),
        DeclareLaunchArgument("params_file",
                              default_value=PathJoinSubstitution([
                                  FindPackageShare("seca_ros"), "config", "seca_params.yaml"]),
                              description="parameter file of all nodes"),
        DeclareLaunchArgument("live_port", default_value="8765",
                              description="TCP port of the live view (ws://localhost:PORT)"),
        live_view,
    ])
