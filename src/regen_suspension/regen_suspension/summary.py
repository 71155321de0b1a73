"""The run summary, computed from what the graph published (the same in every mode).

:class:`SummaryCollector` listens to the car's state blocks, the converter's records, the
battery and the diagnostics, counts missing blocks, and knows when the run is complete
(the last block of the car and of the converter have arrived).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import BatteryState, JointState, PointCloud2
from std_msgs.msg import String

from road_profile_node import graph
from road_profile_node.node_support import subscription


@dataclass
class Summary:
    """What a run gives (SI units)."""

    mean_damper_power_w: float
    rms_damper_power_w: float
    mean_actuator_power_w: float
    mean_harvested_power_w: float
    battery_energy_j: float
    final_soc: float
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    messages_dropped: int
    messages_rejected: int
    messages_published: int
    blocks: int
    state_samples: int
    mode_changes: int
    final_mode: str

    def as_dict(self) -> dict[str, Any]:
        """Plain dict for JSON."""
        return asdict(self)

    def text(self) -> str:
        """Human-readable summary."""
        return "\n".join(
            [
                f"sim time            {self.sim_time_s:10.3f} s   "
                f"(wall {self.wall_time_s:.2f} s, {self.real_time_factor:.1f}× real time)",
                f"mean damper power   {self.mean_damper_power_w:10.3f} W",
                f"RMS damper power    {self.rms_damper_power_w:10.3f} W",
                f"mean machine power  {self.mean_actuator_power_w:10.3f} W   (mechanical, "
                "absorbed by the machine)",
                f"mean harvested      {self.mean_harvested_power_w:10.3f} W   (into the battery)",
                f"battery energy      {self.battery_energy_j:10.1f} J",
                f"final SOC           {self.final_soc:10.5f}",
                f"mode                {self.final_mode} ({self.mode_changes} changes)",
                f"messages dropped    {self.messages_dropped:10d}   rejected "
                f"{self.messages_rejected}",
            ]
        )


class SummaryCollector(Node):
    """Accumulates the summary; ``done`` completes when the last block has arrived."""

    def __init__(self, n_blocks: int, block_ns: int, name: str = "summary_collector") -> None:
        """Listen for a run of ``n_blocks`` blocks of ``block_ns`` each."""
        super().__init__(name)
        self.n_blocks = n_blocks
        self.block_ns = block_ns
        self.done: Future = Future()
        self._p_sum = 0.0
        self._p_sq = 0.0
        self._pa_sum = 0.0
        self._n_samples = 0
        self._harvest_j = 0.0
        self._soc = math.nan
        self._state_k = -1
        self._conv_k = -1
        self._gaps = 0
        self._node_dropped: dict[str, int] = {}
        self._node_rejected: dict[str, int] = {}
        self._node_published: dict[str, int] = {}
        self._modes: list[str] = []
        self._wall0: float | None = None  # set by the first state block: start-up excluded
        self._wall_end: float | None = None
        self._first_k = 0
        subscription(self, graph.SUSPENSION_STATE, self._on_state)
        subscription(self, graph.CONVERTER_STATE, self._on_conv)
        subscription(self, graph.BATTERY_STATE, self._on_battery)
        subscription(self, graph.DIAGNOSTICS, self._on_diag)
        subscription(self, graph.HARVEST_MODE, self._on_mode)

    def start_clock(self) -> None:
        """Forget any earlier start: the wall time counts from the next first state block."""
        self._wall0 = None

    def _block_index(self, stamp_ns: int, last: int) -> int | None:
        k = stamp_ns // self.block_ns
        if k <= last:
            return None
        if k != last + 1:
            self._gaps += int(k - last - 1)
        return int(k)

    def _on_state(self, msg: PointCloud2) -> None:
        try:
            block = graph.unpack_block(msg, graph.STATE_CHANNELS)
        except graph.MessageContentError:
            return
        k = self._block_index(block.start_ns, self._state_k)
        if k is None:
            return
        if self._wall0 is None:
            # The first block took about one block's share of the run: count it as such.
            self._wall0 = time.monotonic()
            self._first_k = k
        self._state_k = k
        p = block.column("damper_power_w")
        self._p_sum += float(np.sum(p))
        self._p_sq += float(np.sum(p * p))
        self._pa_sum += float(np.sum(block.column("actuator_power_w")))
        self._n_samples += len(p)
        self._check_done()

    def _on_conv(self, msg: JointState) -> None:
        try:
            stamp, values = graph.unpack_record(msg, graph.CONVERTER_CHANNELS)
        except graph.MessageContentError:
            return
        k = self._block_index(stamp, self._conv_k)
        if k is None:
            return
        self._conv_k = k
        self._harvest_j += values["harvested_power_w"] * self.block_ns * 1e-9
        self._check_done()

    def _on_battery(self, msg: BatteryState) -> None:
        if math.isfinite(msg.percentage):
            self._soc = float(msg.percentage)

    def _on_mode(self, msg: String) -> None:
        self._modes.append(msg.data)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if "messages_dropped" in values:
                self._node_dropped[status.name] = int(values["messages_dropped"])
            if "messages_rejected" in values:
                self._node_rejected[status.name] = int(values["messages_rejected"])
            if "messages_published" in values:
                self._node_published[status.name] = int(values["messages_published"])

    def _check_done(self) -> None:
        last = self.n_blocks - 1
        if self._state_k >= last and self._conv_k >= last and not self.done.done():
            self._wall_end = time.monotonic()
            self.done.set_result(True)

    @property
    def progress(self) -> float:
        """Fraction of the run computed."""
        return (self._state_k + 1) / self.n_blocks

    def summary(self) -> Summary:
        """The summary of what arrived so far."""
        n = max(self._n_samples, 1)
        sim_s = (self._state_k + 1) * self.block_ns * 1e-9
        # Wall time from the first state block to the end, scaled to the whole run (the
        # first block's own time is not measured): start-up and discovery excluded.
        blocks = self._state_k + 1
        measured = blocks - 1 - self._first_k
        if self._wall0 is None or measured <= 0:
            wall = 0.0
        else:
            wall = ((self._wall_end or time.monotonic()) - self._wall0) * blocks / measured
        modes = self._modes
        changes = sum(1 for a, b in itertools.pairwise(modes) if a != b)
        return Summary(
            mean_damper_power_w=self._p_sum / n,
            rms_damper_power_w=math.sqrt(self._p_sq / n),
            mean_actuator_power_w=self._pa_sum / n,
            mean_harvested_power_w=self._harvest_j / sim_s if sim_s > 0 else 0.0,
            battery_energy_j=self._harvest_j,
            final_soc=self._soc,
            sim_time_s=sim_s,
            wall_time_s=wall,
            real_time_factor=sim_s / wall if wall > 0 else math.inf,
            messages_dropped=self._gaps + sum(self._node_dropped.values()),
            messages_rejected=sum(self._node_rejected.values()),
            messages_published=sum(self._node_published.values()),
            blocks=self._state_k + 1,
            state_samples=self._n_samples,
            mode_changes=changes,
            final_mode=modes[-1] if modes else "",
        )
