"""The four nodes over real rclpy and Fast DDS, in lockstep (issue 5).

Each run goes through ``simulate()`` (the code behind ``ros2 run regen_suspension
simulate``); a tap node in the same process keeps the serialized bytes of every loop
message, so streams can be compared byte for byte.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from road_profile_node import graph

pytestmark = pytest.mark.ros


def _default_rates() -> tuple[float, int]:
    """(blocks per simulated second, samples per block) of the default scenario."""
    from regen_suspension.params import effective_params, installed_config

    road = effective_params([installed_config("scenario_default.yaml")], "road_profile_node")
    rate = float(road["exchange_rate_hz"])
    return rate, round(float(road["physics_rate_hz"]) / rate)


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
# drops, no force limit within reach, the regenerative damping fixed at c1.
IDEAL = [
    "--set",
    "quarter_car_node.mechanical_damping=0.0",
    "--set",
    "harvest_controller.mechanical_damping=0.0",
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
    """Keeps the serialized bytes of every message on the loop topics, by topic."""

    def __init__(self) -> None:
        super().__init__("test_tap")
        self.raw: dict[str, list[bytes]] = {t.name: [] for t in LOOP_TOPICS}
        for t in LOOP_TOPICS:
            self.create_subscription(
                t.msg_type,
                t.name,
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
    from quarter_car_node.actuator import ActuatorLaw
    from quarter_car_node.integrator import QuarterCar
    from quarter_car_node.oracle import expected_damper_power_w
    from quarter_car_node.vehicle import DEFAULT_VEHICLE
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


def test_the_multiprocess_start_waits_for_each_topics_publishers() -> None:
    # What run_multiprocess waits for before it starts the road (which starts the loop):
    # every subscription in its own process matched to the nodes already started.
    from regen_suspension.simulate import expected_publishers

    first = ["boost_converter_node", "harvest_controller", "quarter_car_node"]
    assert expected_publishers(graph.BODY_IMU.name, first) == 1
    assert expected_publishers(graph.BODY_IMU.name, first[:2]) == 0
    assert expected_publishers(graph.ROAD_PROFILE.name, first) == 0
    assert expected_publishers(graph.CLOCK.name, [*first, "road_profile_node"]) == 1
    assert expected_publishers(graph.DIAGNOSTICS.name, first) == 3
    assert expected_publishers("/not/in/the/graph", first) == 0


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


def test_road_changing_class_switches_mode_with_hysteresis(tmp_path: Path) -> None:
    # B -> D -> B at 60 km/h (changes at 20 s and 45 s), comfort preference: row 4 (smooth:
    # regenerative) and row 5 (rough: active) of the decision table.
    summary, tap = run(
        tmp_path,
        "--duration",
        "65",
        "--preference",
        "comfort",
        "--set",
        "road_profile_node.segment_starts=[0.0, 333.333, 750.0]",
        "--set",
        "road_profile_node.segment_classes=[B, D, B]",
    )
    from std_msgs.msg import String

    modes = [deserialize_message(r, String).data for r in tap.raw[graph.HARVEST_MODE.name]]
    assert modes == ["regenerative", "active", "regenerative"]
    # When: the command stamps of the switches, after the road changed and within the
    # estimator's window (5 s) plus the dwell (2 s).
    switches = []
    last = None
    for raw in tap.raw[graph.HARVEST_COMMAND.name]:
        msg = deserialize_message(raw, graph.HARVEST_COMMAND.msg_type)
        stamp, values = graph.unpack_record(msg)
        if last is not None and values["mode"] != last:
            switches.append(stamp * 1e-9)
        last = values["mode"]
    assert len(switches) == 2
    assert 20.0 < switches[0] < 20.0 + 7.0
    assert 45.0 < switches[1] < 45.0 + 7.0
    assert summary["mode_changes"] == 2


def test_non_finite_values_are_rejected_counted_and_not_propagated(tmp_path: Path) -> None:
    class Poison(Node):
        """Sends a road block full of NaN for a time the car has not reached."""

        def __init__(self) -> None:
            super().__init__("poison")
            pub = self.create_publisher(
                graph.ROAD_PROFILE.msg_type, graph.ROAD_PROFILE.name, graph.ROAD_PROFILE.qos
            )
            bad = np.full((20, len(graph.ROAD_CHANNELS)), np.nan)
            pub.publish(graph.pack_block(3_000_000_000, 1_000_000, graph.ROAD_CHANNELS, bad))
            self.diag: list[dict[str, str]] = []
            self.create_subscription(
                graph.DIAGNOSTICS.msg_type,
                graph.DIAGNOSTICS.name,
                self._on_diag,
                graph.DIAGNOSTICS.qos,
            )

        def _on_diag(self, msg) -> None:
            for s in msg.status:
                if s.name.endswith("quarter_car_node"):
                    self.diag.append({kv.key: kv.value for kv in s.values})

    poisons: list[Poison] = []

    def make() -> Poison:
        poisons.append(Poison())
        return poisons[-1]

    from regen_suspension.simulate import simulate

    summary, _ = simulate(["--quiet", "--duration", "6", "--out", str(tmp_path)], extra=[make])
    assert summary.messages_rejected >= 1
    assert any(int(d.get("messages_rejected", 0)) >= 1 for d in poisons[0].diag)
    assert summary.messages_dropped == 0
    assert math.isfinite(summary.mean_damper_power_w)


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
