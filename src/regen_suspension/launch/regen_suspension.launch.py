"""Launch the regenerative suspension graph: road, quarter car, controller, converter.

    ros2 launch regen_suspension regen_suspension.launch.py
    ros2 launch regen_suspension regen_suspension.launch.py \
        params_file:=/path/to/my_scenario.yaml record:=/tmp/run_bag rerun:=true

The default params files (vehicle and scenario) are the installed ones; ``params_file``
is applied after them. The launch ends when the road node has computed the whole
duration. Needs a full ROS 2 install (launch and launch_ros are not on PyPI); the
``simulate`` executable runs the same graph on any machine.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _graph(context, *args, **kwargs):
    share = get_package_share_directory("regen_suspension")
    files = [
        os.path.join(share, "config", "vehicle_default.yaml"),
        os.path.join(share, "config", "scenario_default.yaml"),
    ]
    extra = LaunchConfiguration("params_file").perform(context)
    if extra:
        files.append(extra)
    road = Node(
        package="road_profile_node",
        executable="road_profile_node",
        name="road_profile_node",
        parameters=[*files, {"shutdown_when_done": True}],
        output="screen",
    )
    actions = [
        Node(package=pkg, executable=pkg, name=pkg, parameters=files, output="screen")
        for pkg in ("boost_converter_node", "harvest_controller", "quarter_car_node")
    ]
    record = LaunchConfiguration("record").perform(context)
    if record:
        actions.insert(
            0,
            Node(
                package="regen_suspension",
                executable="record",
                arguments=["--out", record],
                output="screen",
            ),
        )
    if LaunchConfiguration("rerun").perform(context).lower() in ("1", "true", "yes"):
        actions.insert(
            0,
            Node(
                package="regen_suspension",
                executable="rerun_bridge",
                arguments=["--spawn"],
                output="screen",
            ),
        )
    actions.append(road)
    actions.append(
        RegisterEventHandler(
            OnProcessExit(
                target_action=road, on_exit=[EmitEvent(event=Shutdown(reason="run complete"))]
            )
        )
    )
    return actions


def generate_launch_description():
    return LaunchDescription(
        [
            # DDS stays on this host unless the user chose a discovery range.
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE",
                os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value="",
                description="params file applied after the defaults",
            ),
            DeclareLaunchArgument(
                "record",
                default_value="",
                description="record every topic into this bag directory",
            ),
            DeclareLaunchArgument(
                "rerun", default_value="false", description="stream to a spawned Rerun viewer"
            ),
            OpaqueFunction(function=_graph),
        ]
    )
