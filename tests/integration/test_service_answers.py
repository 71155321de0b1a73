"""A service of the project answers a client it has not matched yet (regen_graph.stop).

rmw_fastrtps drops the answer to a request that reaches a service before the service has
matched the client's response reader, after 100 ms, although the client's
``wait_for_service`` was true (ros2/rmw_fastrtps#390, #467): under load ``ros2 param
describe`` (which asks once and waits without a limit) then hangs. Every executable starts
rclpy through :func:`regen_graph.stop.init`, which gives the services the project's Fast DDS
profile: they wait up to 2 s for that match.
"""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from regen_graph import stop

pytestmark = pytest.mark.ros

# A service started as the executables start rclpy, and a client whose response reader can
# never match (transient-local against the service's volatile writer) while its requests
# still arrive: the service then waits the profile's whole max_blocking_time before it drops
# the answer. Prints the longest spin of the service's executor (the wait is inside it).
SERVER_AND_UNMATCHED_CLIENT = """
import time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rcl_interfaces.srv import GetParameters
from regen_graph import stop

stop.init(["service_answers"])
server = Node("service_answers_server")
taken = []
server.create_service(GetParameters, "answers", lambda q, a: taken.append(1) or a)
other = rclpy.Context()
rclpy.init(context=other)
client_node = Node("service_answers_client", context=other)
late = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
client = client_node.create_client(GetParameters, "answers", qos_profile=late)
serve, ask = SingleThreadedExecutor(), SingleThreadedExecutor(context=other)
serve.add_node(server)
ask.add_node(client_node)
end = time.monotonic() + 60.0
sent = -1.0
longest = 0.0
while not taken and time.monotonic() < end:
    if time.monotonic() - sent > 1.0:  # until the client's request writer has matched
        client.call_async(GetParameters.Request())
        sent = time.monotonic()
    ask.spin_once(timeout_sec=0.01)
    t = time.monotonic()
    serve.spin_once(timeout_sec=0.01)
    longest = max(longest, time.monotonic() - t)
print(len(taken), f"{longest:.3f}")
"""


def profile_wait_s() -> float:
    """``max_blocking_time`` of the ``service`` profile in the project's Fast DDS file."""
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(stop.SERVICE_PROFILES).getroot()
    (wait,) = root.findall(".//f:publisher[@profile_name='service']//f:max_blocking_time", ns)
    return (
        float(wait.findtext("f:sec", "0", ns)) + float(wait.findtext("f:nanosec", "0", ns)) / 1e9
    )


def test_a_service_waits_for_a_client_it_has_not_matched_before_it_drops_the_answer() -> None:
    env = {k: v for k, v in os.environ.items() if k != stop.PROFILES_FILE}
    res = subprocess.run(
        [sys.executable, "-c", SERVER_AND_UNMATCHED_CLIENT],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    taken, longest = res.stdout.split()
    assert taken == "1", res.stderr[-3000:]
    # rmw_fastrtps' own wait is 0.1 s; the project's profile makes it its 2 s (at least:
    # the wait for a reader that cannot match always runs to its end).
    assert profile_wait_s() == 2.0
    assert float(longest) >= profile_wait_s() - 0.05, res.stderr[-3000:]
    assert "client will not receive response" in res.stderr  # the drop it delays


def test_the_users_own_fast_dds_profiles_are_left_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert stop.patient_services({})[stop.PROFILES_FILE] == str(stop.SERVICE_PROFILES)
    assert stop.SERVICE_PROFILES.is_file()
    mine = {stop.PROFILES_FILE: "/etc/mine.xml"}
    assert stop.patient_services(mine) == {stop.PROFILES_FILE: "/etc/mine.xml"}
    fast3 = {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}
    assert stop.PROFILES_FILE not in stop.patient_services(fast3)
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<dds/>", encoding="utf-8")
    assert stop.PROFILES_FILE not in stop.patient_services({})
