"""Replay run: replay + observer + recorder. The observer estimates again from the
bag's motor samples; the recorder writes a new bag with them.

    ros2 launch seca_ros seca_replay.launch.py bag:=out/demo/bag output:=out/replayed

Only the bag's inputs are replayed (motor state and truth, recorded under /seca),
moved to ``namespace``; the recorded estimates are not, the observer makes them anew.
When the replay reaches the end of the bag the launch shuts down (OnProcessExit ->
Shutdown: SIGINT to all; the recorder closes its bag). ``use_sim_time:=true``: the
replay publishes /clock from the bag's log time.
"""

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    IncludeLaunchDescription,
    RegisterEventHandler,
    Shutdown,
    TimerAction,
)
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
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

#: the inputs of the observer, as our recorders and `seca` commands name them in a bag
REPLAYED = ["/seca/motor/state", "/seca/truth/load_torque", "/seca/truth/clutch",
            "/seca/truth/kiss_point"]


DRAIN_S = 3.0  # [s] from the end of the input to the shutdown

def generate_launch_description() -> LaunchDescription:
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    replay = Node(
        package="seca_ros", executable="replay", name="replay", namespace=namespace,
        output="screen",
        parameters=[{
            "bag": ParameterValue(LaunchConfiguration("bag"), value_type=str),
            "topics": REPLAYED,
            "namespace_from": "/seca",
            "namespace_to": ["/", namespace],
            "publish_clock": use_sim_time,
            "wait_for_subscribers_s": 10.0,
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
        DeclareLaunchArgument("bag", description="rosbag2 directory or .mcap file to replay"),
        DeclareLaunchArgument("output", default_value="",
                              description="bag directory the recorder creates "
                                          "('' = rosbag2_<date-time>)"),
        DeclareLaunchArgument("namespace", default_value="seca",
                              description="namespace of all nodes and replayed topics"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="true: replay publishes /clock from the bag"),
        DeclareLaunchArgument("calibration_file", default_value="",
                              description="a seca calibrate fragment for the observer, "
                                          "on top of params_file ('' = none)"),
        DeclareLaunchArgument("params_file",
                              default_value=PathJoinSubstitution([
                                  FindPackageShare("seca_ros"), "config", "seca_params.yaml"]),
                              description="parameter file of observer and recorder"),
        DeclareLaunchArgument("live_view", default_value="false",
                              description="true: a live_view node (Foxglove WebSocket server) "
                                          "runs beside the others"),
        DeclareLaunchArgument("live_port", default_value="8765",
                              description="TCP port of the live view (ws://localhost:PORT)"),
        live_view,
        observer,
        recorder,
        # the replay waits for one subscriber per topic; starting it after the other
        # two have had time to come up keeps the first samples for both of them
        TimerAction(period=2.0, actions=[replay]),
        # the observer and the recorder still hold the last samples' work when the
        # replay exits: they get DRAIN_S before the SIGINT of the shutdown
        RegisterEventHandler(OnProcessExit(
            target_action=replay,
            on_exit=[TimerAction(period=DRAIN_S, actions=[
                Shutdown(reason="replay reached the end of the bag")])])),
    ])
