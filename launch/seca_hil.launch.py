"""HIL run: plant_sim + observer + recorder in one namespace.

    ros2 launch seca_ros seca_hil.launch.py scenario:=mu_high output:=out/hil_bag

plant_sim runs the scenario once (``at_end: exit``); when it exits the whole launch
shuts down (OnProcessExit -> Shutdown), which sends SIGINT to the observer and the
recorder, and the recorder closes its bag. ``use_sim_time:=true`` runs the plant on
simulated time (it publishes /clock; the other nodes follow it).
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


DRAIN_S = 3.0  # [s] from the end of the input to the shutdown

def generate_launch_description() -> LaunchDescription:
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    # the plant is the clock: on simulated time it publishes /clock itself
    time_mode = PythonExpression(["'sim' if '", LaunchConfiguration("use_sim_time"),
                                  "'.lower() in ('true', '1') else 'wall'"])
    plant = Node(
        package="seca_ros", executable="plant_sim", name="plant_sim", namespace=namespace,
        output="screen",
        parameters=[params_file, {
            "scenario": ParameterValue(LaunchConfiguration("scenario"), value_type=str),
            "time_mode": ParameterValue(time_mode, value_type=str),
            "at_end": "exit",
            # observer and recorder on motor/state, the recorder on the truth topics
            "min_subscribers": 2,
            "min_truth_subscribers": 1,
            "wait_timeout_s": 30.0,
            "start_delay_s": 1.0,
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
        DeclareLaunchArgument("scenario", default_value="nominal",
                              description="named scenario of seca_ros.scenario.scenarios"),
        DeclareLaunchArgument("output", default_value="",
                              description="bag directory the recorder creates "
                                          "('' = rosbag2_<date-time>)"),
        DeclareLaunchArgument("namespace", default_value="seca",
                              description="namespace of all nodes and topics"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="true: the plant publishes /clock, the others use it"),
        DeclareLaunchArgument("calibration_file", default_value="",
                              description="a seca calibrate fragment for the observer, "
                                          "on top of params_file ('' = none)"),
        DeclareLaunchArgument("params_file",
                              default_value=PathJoinSubstitution([
                                  FindPackageShare("seca_ros"), "config", "seca_params.yaml"]),
                              description="parameter file of all nodes"),
        DeclareLaunchArgument("live_view", default_value="false",
                              description="true: a live_view node (Foxglove WebSocket server) "
                                          "runs beside the others"),
        DeclareLaunchArgument("live_port", default_value="8765",
                              description="TCP port of the live view (ws://localhost:PORT)"),
        live_view,
        observer,
        recorder,
        plant,
        # the observer and the recorder still hold the last samples' work when the
        # plant exits: they get DRAIN_S before the SIGINT of the shutdown
        RegisterEventHandler(OnProcessExit(
            target_action=plant,
            on_exit=[TimerAction(period=DRAIN_S, actions=[
                Shutdown(reason="plant_sim finished its scenario")])])),
    ])
