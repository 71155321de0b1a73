"""The four nodes over real rclpy and Fast DDS, in lockstep (issue 5).

Each run goes through ``simulate()`` (the code behind ``ros2 run regen_suspension
simulate``); a tap node in the same process keeps the serialized bytes of every loop
message, so streams can be compared byte for byte.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from regen_graph import graph

pytestmark = pytest.mark.ros


def _default_rates() -> tuple[float, int]:
    """(blocks per simulated second, samples per block) of the default scenario."""
    from road_profile_node.config import RoadConfig

    road = RoadConfig()
    return road.exchange_rate_hz, road.timing.samples


BLOCKS_PER_S, SAMPLES_PER_BLOCK = _default_rates()

LOOP_TOPICS = (
    graph.ROAD_PROFILE,
    graph.SUSPENSION_STATE,
    graph.ACTUATOR_LAW,
    graph.HARVEST_COMMAND,
    graph.CONVERTER_STATE,
    graph.BATTERY_STATE,
    graph.BODY_IMU,
    graph.WHEEL_IMU,
    graph.ROUGHNESS,
    graph.HARVEST_MODE,
)

# The electric damper emulating the passive c1 ideally: no mechanical damper, no diode
# drops, no force limit within reach, the regenerative damping fixed at c1. (The
# controller takes the car's mechanical damper from /suspension/vehicle.)
IDEAL = [
    "--set",
    "quarter_car_node.mechanical_damping=0.0",
    "--set",
    "harvest_controller.strategy=regen",
    "--set",
    "harvest_controller.regen_damping=1388.0",
    "--set",
    "boost_converter_node.diode_forward_voltage_v=0.0",
    "--set",
    "boost_converter_node.machine_current_limit_a=1000000.0",
]


class Tap(Node):
    """Keeps the serialized bytes of every message on the loop topics, by topic.

    In simulate's process, so in the run's namespace (relative names); simulate starts it
    before the graph, and the nodes wait for it (``wait_for``): it gets every message.
    """

    def __init__(self) -> None:
        super().__init__("test_tap")
        self.raw: dict[str, list[bytes]] = {t.name: [] for t in LOOP_TOPICS}
        for t in LOOP_TOPICS:
            self.create_subscription(
                t.msg_type,
                t.relative,
                lambda m, n=t.name: self.raw[n].append(bytes(m)),
                t.qos,
                raw=True,
            )


def same_payload(a: bytes, b: bytes) -> bool:
    """Equal CDR payloads: Fast DDS pads a payload to a multiple of 4 bytes when it
    crosses processes, so a trailing pad of up to 3 zero bytes is not a difference."""
    short, long_ = sorted((a, b), key=len)
    pad = long_[len(short) :]
    return long_.startswith(short) and len(pad) < 4 and pad.strip(b"\x00") == b""


def run(tmp_path: Path, *argv: str, processes: str = "composed") -> tuple[dict, Tap]:
    from regen_suspension.simulate import simulate

    taps: list[Tap] = []

    def make_tap() -> Tap:
        taps.append(Tap())
        return taps[-1]

    summary, _ = simulate(
        ["--quiet", "--processes", processes, "--out", str(tmp_path), *argv], extra=[make_tap]
    )
    return summary.as_dict(), taps[0]


def state_column(tap: Tap, channel: str) -> np.ndarray:
    cols = []
    for raw in tap.raw[graph.SUSPENSION_STATE.name]:
        block = graph.unpack_block(deserialize_message(raw, graph.SUSPENSION_STATE.msg_type))
        cols.append(block.column(channel))
    return np.concatenate(cols)


def test_ideal_emulation_matches_the_pure_core_and_the_oracle(tmp_path: Path) -> None:
    from quarter_car_node.integrator import QuarterCar
    from quarter_car_node.oracle import expected_damper_power_w
    from quarter_car_node.vehicle import DEFAULT_VEHICLE
    from regen_graph.wire import ActuatorLaw
    from road_profile_node.drive import RoadBlockSource, SpeedProfile
    from road_profile_node.road import RoadSpec

    summary, tap = run(tmp_path, "--duration", "120", *IDEAL)
    assert summary["messages_dropped"] == 0
    assert summary["blocks"] == 120 * BLOCKS_PER_S
    power = state_column(tap, "damper_power_w")
    assert len(power) == 120_000

    # The pure core on the same road: the passive car with its mechanical c1.
    speed = SpeedProfile.constant(60 / 3.6)
    source = RoadBlockSource(RoadSpec.from_class("C"), 1, 1e-3, SAMPLES_PER_BLOCK, speed)
    car = QuarterCar(DEFAULT_VEHICLE, 1e-3)
    core = np.concatenate(
        [
            car.step_block(source.block(k)[:, 0], ActuatorLaw.open_circuit()).damper_power_w
            for k in range(round(120 * BLOCKS_PER_S))
        ]
    )
    assert np.mean(power) == pytest.approx(np.mean(core), rel=1e-9)
    np.testing.assert_allclose(power, core, rtol=1e-6, atol=1e-9 * np.max(core))

    # The oracle, within the run's own Monte-Carlo error (batch means over 10 s batches,
    # much longer than the correlation time of P(t)).
    oracle = expected_damper_power_w(DEFAULT_VEHICLE, RoadSpec.from_class("C"), 60 / 3.6)
    batches = power.reshape(12, -1).mean(axis=1)
    ci95 = 1.96 * batches.std(ddof=1) / math.sqrt(len(batches))
    assert abs(np.mean(power) - oracle) < max(ci95, 0.02 * oracle)


def test_two_runs_with_the_same_seed_give_identical_streams(tmp_path: Path) -> None:
    _, a = run(tmp_path / "a", "--duration", "6")
    _, b = run(tmp_path / "b", "--duration", "6")
    for t in LOOP_TOPICS:
        assert a.raw[t.name] == b.raw[t.name], t.name
    assert len(a.raw[graph.SUSPENSION_STATE.name]) == 6 * BLOCKS_PER_S


def test_composed_and_multiprocess_give_identical_streams(tmp_path: Path) -> None:
    sa, a = run(tmp_path / "a", "--duration", "4")
    sb, b = run(tmp_path / "b", "--duration", "4", processes="multi")
    assert sa["messages_dropped"] == sb["messages_dropped"] == 0
    for t in LOOP_TOPICS:
        assert len(a.raw[t.name]) == len(b.raw[t.name]), t.name
        assert all(same_payload(x, y) for x, y in zip(a.raw[t.name], b.raw[t.name], strict=True))
    assert sa["mean_damper_power_w"] == sb["mean_damper_power_w"]


def test_a_node_holds_its_first_messages_for_the_topics_consumers() -> None:
    # Who a publisher waits for before its first message (the topics are volatile): the
    # loop's consumers, the summary where it subscribes, any other listener everywhere.
    assert graph.required_subscribers(graph.ROAD_PROFILE) == ("quarter_car_node",)
    listeners = ["summary_collector", "recorder"]
    assert graph.required_subscribers(graph.ROAD_PROFILE, listeners) == (
        "quarter_car_node",
        "summary_collector",
        "recorder",
    )
    assert graph.required_subscribers(graph.BODY_IMU, listeners) == ("recorder",)
    # a node that takes one topic only is waited for there only (it stalled every other)
    one = ["poison:suspension/state"]
    assert graph.required_subscribers(graph.ROAD_PROFILE, one) == ("quarter_car_node",)
    assert graph.required_subscribers(graph.SUSPENSION_STATE, one)[-1] == "poison"
    assert graph.required_subscribers(graph.ACTUATOR_LAW) == (
        "quarter_car_node",
        "road_profile_node",
    )
    # the summary's subscriptions are those the contract names for it
    import rclpy

    from regen_suspension.summary import SummaryCollector

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = SummaryCollector(1, 1, context=context)
        taken = sorted(s.topic_name for s in node.subscriptions)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert taken == sorted(t.name for t in graph.topics_taken_by(graph.SUMMARY))


def test_summary_keys_and_energy_flow(tmp_path: Path) -> None:
    summary, _ = run(tmp_path, "--duration", "10")
    for key in (
        "mean_damper_power_w",
        "rms_damper_power_w",
        "mean_harvested_power_w",
        "battery_energy_j",
        "final_soc",
        "sim_time_s",
        "wall_time_s",
        "real_time_factor",
        "messages_dropped",
    ):
        assert key in summary
    assert summary["sim_time_s"] == pytest.approx(10.0)
    assert summary["messages_dropped"] == 0
    assert 0.0 <= summary["final_soc"] <= 1.0
    # What reaches the battery is less than what the damper absorbed.
    assert summary["mean_harvested_power_w"] < summary["mean_damper_power_w"]


def _block_values(tap: Tap, topic: graph.Topic) -> list[tuple[int, np.ndarray]]:
    """(stamp, values) of every block or record a tap kept, in order."""
    out = []
    for raw in tap.raw[topic.name]:
        if topic.msg_type is graph.ROAD_PROFILE.msg_type:
            block = graph.decode_block(raw, topic.channels)
            out.append((block.start_ns, np.asarray(block.data)))
        else:
            stamp, values = graph.decode_record(raw, topic.channels)
            out.append((stamp, np.asarray(values)))
    return out


def _assert_like_the_reference(tap: Tap, res) -> None:
    """The graph's streams against the reference loop's, block by block.

    Tolerance: the graph and the reference run the same stages over the same bytes on one
    machine, so they agree to the bit; 1e-9 (relative, with an absolute floor of 1e-9 of
    each channel's largest magnitude, for values that cross zero) is the issue's bound
    and leaves room only for nothing.
    """
    blocks = res.scenario.blocks
    block_ns = res.scenario.timing.block_ns
    state = _block_values(tap, graph.SUSPENSION_STATE)
    assert [t for t, _ in state] == [k * block_ns for k in range(blocks)]
    got = np.concatenate([v for _, v in state])
    scale = np.max(np.abs(res.state), axis=0)
    for c in range(res.state.shape[1]):
        np.testing.assert_allclose(
            got[:, c], res.state[:, c], rtol=1e-9, atol=1e-9 * scale[c], err_msg=str(c)
        )
    conv = _block_values(tap, graph.CONVERTER_STATE)
    assert len(conv) == blocks
    conv_values = np.array([v for _, v in conv])
    conv_scale = np.max(np.abs(res.converter), axis=0)
    np.testing.assert_allclose(conv_values, res.converter, rtol=1e-9, atol=1e-9 * conv_scale.max())
    # The battery: its first report (t = 0), then one after each block, as a float32.
    socs = [
        deserialize_message(raw, graph.BATTERY_STATE.msg_type).percentage
        for raw in tap.raw[graph.BATTERY_STATE.name]
    ]
    assert len(socs) == blocks + 1
    np.testing.assert_allclose(socs[1:], res.soc, rtol=1e-9, atol=0.0)
    # The mode of each block: the command in force over it (the commands for 0 .. blocks).
    commands = _block_values(tap, graph.HARVEST_COMMAND)
    assert len(commands) == blocks + 1
    assert [int(v[0]) for _, v in commands[:blocks]] == res.mode.tolist()


def test_graph_composed_and_multiprocess_match_the_reference_loop(
    tmp_path: Path, install_dir: Path
) -> None:
    """Road B -> D -> B (the installed example config/road_b_d_b.yaml): the adaptive
    controller switches regenerative -> active -> regenerative. simulate composed, simulate
    with one process per node, and run_closed_loop on the scenario the nodes' parameters
    make: the same per-block streams of state, converter, battery and mode."""
    from std_msgs.msg import String

    from regen_suspension.closed_loop import run_closed_loop, scenario_from_params
    from regen_suspension.params import effective_params

    params_file = (
        install_dir
        / "regen_suspension"
        / "share"
        / "regen_suspension"
        / "config"
        / "road_b_d_b.yaml"
    )
    scenario = scenario_from_params(
        {node: effective_params([params_file], node) for node in graph.NODE_NAMES}
    )
    res = run_closed_loop(scenario)
    assert [m for _, m in res.mode_history()] == ["regenerative", "active", "regenerative"]

    summaries = {}
    for processes in ("composed", "multi"):
        summary, tap = run(
            tmp_path / processes, "--params-file", str(params_file), processes=processes
        )
        summaries[processes] = summary
        assert summary["messages_dropped"] == summary["messages_refused"] == 0
        _assert_like_the_reference(tap, res)
        modes = [deserialize_message(r, String).data for r in tap.raw[graph.HARVEST_MODE.name]]
        assert modes == ["regenerative", "active", "regenerative"]
        # When: the command stamps of the switches, after the road changed (at 20 s and
        # 45 s) and within the estimator's window (5 s) plus the dwell (2 s).
        switches = []
        last = None
        for stamp, values in _block_values(tap, graph.HARVEST_COMMAND):
            if last is not None and values[0] != last:
                switches.append(stamp * 1e-9)
            last = values[0]
        assert len(switches) == 2
        assert 20.0 < switches[0] < 20.0 + 7.0
        assert 45.0 < switches[1] < 45.0 + 7.0
    # The totals come from one place (RunTotals), so the same streams give the same totals.
    reference = res.totals.as_dict()
    for processes, summary in summaries.items():
        for key, value in reference.items():
            assert summary[key] == value, (processes, key)
    assert summaries["composed"]["mode_changes"] == 2


class Poison(Node):
    """Publishes a road block full of NaN for block 60 once the car has computed block 20.

    Its publisher appears only then (in the run's namespace): a second road publisher, which
    the car refuses at its next road block, before the NaN block is sent.
    """

    def __init__(self) -> None:
        super().__init__("poison")
        self._pub = None
        self.created = False
        self.create_subscription(
            graph.SUSPENSION_STATE.msg_type,
            graph.SUSPENSION_STATE.relative,
            self._on_state,
            graph.SUSPENSION_STATE.qos,
            raw=True,
        )
        self.sent = False

    def _on_state(self, raw: bytes) -> None:
        block = graph.decode_block(raw, graph.STATE_CHANNELS)
        if block.start_ns < 20 * SAMPLES_PER_BLOCK * 1_000_000 or self.sent:
            return
        if self._pub is None:
            self._pub = self.create_publisher(
                graph.ROAD_PROFILE.msg_type, graph.ROAD_PROFILE.relative, graph.ROAD_PROFILE.qos
            )
            self.created = True
        if self._pub.get_subscription_count() == 0:
            return  # not matched yet: a volatile message would go nowhere
        bad = np.full((SAMPLES_PER_BLOCK, len(graph.ROAD_CHANNELS)), np.nan)
        start = 60 * SAMPLES_PER_BLOCK * 1_000_000
        self._pub.publish(graph.pack_block(start, 1_000_000, graph.ROAD_CHANNELS, bad))
        self.sent = True


def test_a_refused_block_ends_the_run_with_its_node_topic_and_block(tmp_path: Path) -> None:
    """A NaN road block from a second publisher in the middle of a long run: the car
    refuses it (naming both publishers), says so at once on /diagnostics (ERROR), and
    simulate ends with that error, not with its timeout (60 s here, against a 600 s run:
    a stall would end there instead). The NaN from the road's own publisher:
    tests/integration/test_lockstep_live.py."""
    from regen_suspension.simulate import SimulationError, simulate

    poisons: list[Poison] = []

    def make() -> Poison:
        poisons.append(Poison())
        return poisons[-1]

    with pytest.raises(SimulationError) as err:
        simulate(
            ["--quiet", "--duration", "600", "--timeout", "60", "--out", str(tmp_path)],
            extra=[make],
        )
    message = str(err.value)
    assert "did not complete" not in message
    # Refused at the first road block after the second publisher appeared (block 20 on),
    # before its NaN block 60: one publisher per input.
    found = re.search(r"quarter_car_node refused /road/profile block (\d+) ", message)
    assert found is not None and 20 <= int(found.group(1)) <= 60, message
    assert "2 publishers on /sim_" in message and "/poison, /sim_" in message, message
    assert "/road_profile_node (a second graph or a stray publisher" in message
    assert poisons[0].created


def test_what_if_replays_the_recorded_road_into_the_live_graph(tmp_path: Path) -> None:
    from regen_suspension.simulate import simulate

    bag = tmp_path / "bag"
    base = ["--quiet", "--duration", "8"]
    rec, _ = simulate(
        [
            *base,
            "--record",
            str(bag),
            "--out",
            str(tmp_path / "a"),
            "--preference",
            "battery_saving",
        ]
    )
    same, _ = simulate(
        [
            "--quiet",
            "--replay-road",
            str(bag),
            "--out",
            str(tmp_path / "b"),
            "--preference",
            "battery_saving",
        ]
    )
    other, _ = simulate(
        [
            "--quiet",
            "--replay-road",
            str(bag),
            "--out",
            str(tmp_path / "c"),
            "--preference",
            "comfort",
        ]
    )
    assert (bag / "metadata.yaml").is_file()
    assert same.blocks == rec.blocks == 8 * BLOCKS_PER_S
    # The same road and the same graph give the same run; another preference another one.
    assert same.battery_energy_j == rec.battery_energy_j
    assert same.mean_damper_power_w == rec.mean_damper_power_w
    assert other.battery_energy_j < 0.8 * rec.battery_energy_j
