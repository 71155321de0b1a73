"""The totals of a run, from its per-block streams, no rclpy: computed here and only here.

``simulate``'s summary (from the messages), the reference loop (from its cores) and a
bag's energy figures (from the recorded messages) all feed :class:`RunTotals` block by
block, in block order, so that the same streams give the same totals to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

_sum = np.add.reduce


@dataclass
class RunTotals:
    """Running totals of one run.

    Args:
        block_s: Duration of an exchange block (s).

    Attributes:
        state_blocks: State blocks taken.
        converter_blocks: Converter records taken.
        samples: State samples taken.
        battery_energy_j: Σ harvested power × block duration, into the battery's EMF (J).
        final_soc: The last state of charge reported (NaN before any).
        modes: The modes in force, in order, each once per change.
    """

    block_s: float
    state_blocks: int = 0
    converter_blocks: int = 0
    samples: int = 0
    battery_energy_j: float = 0.0
    final_soc: float = math.nan
    modes: list[str] = field(default_factory=list)
    _damper_sum_w: float = 0.0
    _damper_square_sum_w2: float = 0.0
    _actuator_sum_w: float = 0.0

    def add_state(
        self, damper_power_w: npt.NDArray[np.float64], actuator_power_w: npt.NDArray[np.float64]
    ) -> None:
        """Take one state block's damper power and actuator power samples (W)."""
        # (np.add.reduce is np.sum's reduction without its argument handling)
        self.add_state_sums(
            float(_sum(damper_power_w)),
            float(np.dot(damper_power_w, damper_power_w)),
            float(_sum(actuator_power_w)),
            len(damper_power_w),
        )

    def add_state_sums(
        self, damper_sum_w: float, damper_square_sum_w2: float, actuator_sum_w: float, samples: int
    ) -> None:
        """Take one state block as its sums over ``samples`` samples.

        The sums of the damper power (W), of its square (W²) and of the actuator power
        (W): :meth:`add_state` for a caller that has the sums already (as ``np.sum`` and
        ``np.dot`` take them, for the same totals to the bit).
        """
        self._damper_sum_w += damper_sum_w
        self._damper_square_sum_w2 += damper_square_sum_w2
        self._actuator_sum_w += actuator_sum_w
        self.samples += samples
        self.state_blocks += 1

    def add_converter(self, harvested_power_w: float) -> None:
        """Take one converter record's block mean of the harvested power (W)."""
        self.battery_energy_j += harvested_power_w * self.block_s
        self.converter_blocks += 1

    def add_soc(self, soc: float) -> None:
        """Take a reported state of charge."""
        self.final_soc = float(soc)

    def add_mode(self, mode: str) -> None:
        """Take the mode in force (counted once per change)."""
        if not self.modes or self.modes[-1] != mode:
            self.modes.append(mode)

    @property
    def sim_time_s(self) -> float:
        """Simulated time covered by the state blocks (s)."""
        return self.state_blocks * self.block_s

    @property
    def mean_damper_power_w(self) -> float:
        """Mean power absorbed by the mechanical damper and the machine (W)."""
        return self._damper_sum_w / max(self.samples, 1)

    @property
    def rms_damper_power_w(self) -> float:
        """RMS of the damper power (W)."""
        return math.sqrt(self._damper_square_sum_w2 / max(self.samples, 1))

    @property
    def mean_actuator_power_w(self) -> float:
        """Mean F_act·v_d (W, > 0: absorbed by the machine)."""
        return self._actuator_sum_w / max(self.samples, 1)

    @property
    def mean_harvested_power_w(self) -> float:
        """Mean power into the battery's EMF over the simulated time (W, < 0: drawn)."""
        duration = self.converter_blocks * self.block_s
        return self.battery_energy_j / duration if duration > 0 else 0.0

    @property
    def mode_changes(self) -> int:
        """Mode changes."""
        return max(len(self.modes) - 1, 0)

    @property
    def final_mode(self) -> str:
        """The mode in force at the end ("" before any)."""
        return self.modes[-1] if self.modes else ""

    def as_dict(self) -> dict[str, Any]:
        """The totals under the summary's keys."""
        return {
            "mean_damper_power_w": self.mean_damper_power_w,
            "rms_damper_power_w": self.rms_damper_power_w,
            "mean_actuator_power_w": self.mean_actuator_power_w,
            "mean_harvested_power_w": self.mean_harvested_power_w,
            "battery_energy_j": self.battery_energy_j,
            "final_soc": self.final_soc,
            "sim_time_s": self.sim_time_s,
            "blocks": self.state_blocks,
            "state_samples": self.samples,
            "mode_changes": self.mode_changes,
            "final_mode": self.final_mode,
        }
