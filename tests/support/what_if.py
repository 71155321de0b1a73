"""The what-if in a test: re-run live nodes on a recorded road, and a bag's energy figures.

``simulate --replay-road`` is the user's what-if; these helpers let a test drive its own
nodes (e.g. the synthetic graph) with the replayer and compare the bags.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import BatteryState, JointState, PointCloud2

from regen_graph import graph
from regen_graph.totals import RunTotals
from regen_suspension.bag import NS_PER_S, BagReader
from regen_suspension.replay import ROAD, Replayer, ReplayResult
from support.spin import spin_until_done
from support.synthetic_graph import begin, wait_matched


@dataclass(frozen=True)
class EnergySummary:
    """Energy figures of a recorded run (from the bag alone).

    Attributes:
        harvested_energy_j: Σ ``harvested_power_w`` × block duration over
            ``/converter/state`` (into the battery's EMF; < 0 when the machine drives).
        mean_damper_power_w: Mean of ``damper_power_w`` over every ``/suspension/state``
            sample.
        final_soc: Last ``/battery/state`` percentage (NaN when none).
        converter_records: ``/converter/state`` records used.
        state_samples: ``/suspension/state`` samples used.
    """

    harvested_energy_j: float
    mean_damper_power_w: float
    final_soc: float
    converter_records: int
    state_samples: int


def bag_energy(bag: Path | str) -> EnergySummary:
    """The energy figures of a run from its bag, through the run totals of the graph."""
    with BagReader(bag) as reader:
        have = set(reader.topics)
        conv = graph.CONVERTER_STATE.name
        records = (
            [
                graph.unpack_record(deserialize_message(m.data, JointState))
                for m in reader.messages([conv])
            ]
            if conv in have
            else []
        )
        stamps = [stamp for stamp, _ in records]
        block_s = float(np.median(np.diff(stamps))) / NS_PER_S if len(stamps) > 1 else 0.0
        totals = RunTotals(block_s)
        for _, values in records:
            totals.add_converter(values["harvested_power_w"])
        if graph.SUSPENSION_STATE.name in have:
            for m in reader.messages([graph.SUSPENSION_STATE.name]):
                block = graph.unpack_block(deserialize_message(m.data, PointCloud2))
                totals.add_state(block.column("damper_power_w"), block.column("actuator_power_w"))
        if graph.BATTERY_STATE.name in have:
            for m in reader.messages([graph.BATTERY_STATE.name]):
                totals.add_soc(deserialize_message(m.data, BatteryState).percentage)
    return EnergySummary(
        harvested_energy_j=totals.battery_energy_j,
        mean_damper_power_w=totals.mean_damper_power_w if totals.samples else math.nan,
        final_soc=totals.final_soc,
        converter_records=totals.converter_blocks,
        state_samples=totals.samples,
    )


def what_if(
    bag: Path | str,
    nodes: Sequence[Node],
    *,
    record_to: Path | str | None = None,
    topics: Sequence[str] = (ROAD,),
    lookahead: int = 2,
    timeout_s: float = 600.0,
    settle_s: float = 0.5,
) -> ReplayResult:
    """Re-run the graph on a recorded road: replay ``topics`` in lockstep into ``nodes``.

    ``nodes`` are the live car, controller and converter, already constructed in the
    current rclpy context. They are spun with the replayer (and a recorder writing
    ``record_to``) on one EventsExecutor until the loop has taken the last recorded road
    block. The caller destroys ``nodes``; compare the runs with :func:`bag_energy`.

    Raises:
        TimeoutError: the re-run took longer than ``timeout_s``.
    """
    from rclpy.experimental import EventsExecutor

    from regen_suspension.record import Recorder

    executor = EventsExecutor()
    recorder = Recorder(record_to) if record_to is not None else None
    replayer: Replayer | None = None
    try:
        for n in [*([recorder] if recorder else []), *nodes]:
            executor.add_node(n)
        end = time.monotonic() + settle_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        wait_matched(executor, [*([recorder] if recorder else []), *nodes])
        begin(nodes)
        replayer = Replayer(bag, topics, lockstep=True, lookahead=lookahead)
        executor.add_node(replayer)
        spin_until_done(executor, replayer, replayer.done, timeout_s)
        end = time.monotonic() + settle_s  # let the last records arrive
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        return replayer.result
    finally:
        executor.shutdown()
        if replayer is not None:
            replayer.destroy_node()
        if recorder is not None:
            recorder.destroy_node()
