"""Launch the regenerative suspension graph: road, quarter car, controller, converter.

    ros2 launch regen_suspension regen_suspension.launch.py
    ros2 launch regen_suspension regen_suspension.launch.py \
        params_file:=/path/to/my_scenario.yaml record:=/tmp/run_bag rerun:=true

The nodes' own defaults are the default scenario; ``params_file`` holds the overrides
(e.g. the installed ``config/road_b_d_b.yaml``); ``namespace`` moves the whole graph. The
``summary`` prints the run's summary at the end and ends the launch (exit code 0, or 1
when the run ended on an error); a process that exits non-zero ends it with that code.
What is decided here (the checks, the node list, the exit policy) lives in
:mod:`regen_suspension.launch_support`. Needs a full ROS 2 install (launch and launch_ros
are not on PyPI); the ``simulate`` executable runs the same graph on any machine.
"""

import atexit
import os

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from regen_graph.stop import DISCOVERY_RANGE, keep_local_discovery
from regen_suspension import launch_support as ls

POLICY = ls.ExitPolicy()


def _graph(context, *args, **kwargs):
    def arg(name):
        return LaunchConfiguration(name).perform(context)

    # Checked before anything starts: a bad argument ends the launch with its reason.
    params_file = ls.check_params_file(arg("params_file"))
    record = ls.check_record_dir(arg("record"))
    bridge = ls.bridge_arguments(arg("rerun"))
    actions = []
    for p in ls.processes(params_file, record, bridge):
        node = Node(
            package=p.package,
            executable=p.executable,
            name=p.node_name,
            namespace=arg("namespace"),
            parameters=list(p.parameters),
            arguments=list(p.arguments),
            output="screen",
        )

        def on_exit(event, _context, p=p):
            reason = POLICY.on_exit(p.name, p.role, event.returncode)
            if reason is None:
                return None
            return [LogInfo(msg=f"[launch] {reason}"), EmitEvent(event=Shutdown(reason=reason))]

        actions += [node, RegisterEventHandler(OnProcessExit(target_action=node, on_exit=on_exit))]
    return actions


def generate_launch_description():
    atexit.register(POLICY.exit_hook)
    return LaunchDescription(
        [
            # DDS stays on this host unless the user set a (non-empty) discovery range.
            SetEnvironmentVariable(
                DISCOVERY_RANGE, keep_local_discovery(dict(os.environ))[DISCOVERY_RANGE]
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value="",
                description="params file of overrides (the defaults are the nodes' own)",
            ),
            DeclareLaunchArgument(
                "record",
                default_value="",
                description="record every topic into this bag directory (new or empty)",
            ),
            DeclareLaunchArgument(
                "rerun",
                default_value="false",
                description="stream to Rerun: true (spawn a viewer), connect[:ADDR] or "
                "save:PATH.rrd",
            ),
            DeclareLaunchArgument(
                "namespace", default_value="", description="the graph's namespace"
            ),
            OpaqueFunction(function=_graph),
        ]
    )
