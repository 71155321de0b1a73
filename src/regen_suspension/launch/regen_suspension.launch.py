"""Launch the regenerative suspension graph: road, quarter car, controller, converter.

    ros2 launch regen_suspension regen_suspension.launch.py
    ros2 launch regen_suspension regen_suspension.launch.py \
        params_file:=/path/to/my_scenario.yaml record:=/tmp/run_bag rerun:=true

The nodes' own defaults are the default scenario; ``params_file`` holds the overrides
(e.g. the installed ``config/road_b_d_b.yaml``). The launch ends when the road node has
computed the whole duration, or when it ends the run on a refused block. Needs a full
ROS 2 install (launch and launch_ros are not on PyPI); the
``simulate`` executable runs the same graph on any machine.
"""

import os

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
    extra = LaunchConfiguration("params_file").perform(context)
    files = [extra] if extra else []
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
                description="params file of overrides (the defaults are the nodes' own)",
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
