"""The two wire types of the loop, no rclpy: the actuator law and the controller's command.

Both travel as records (``contract.LAW_CHANNELS``, ``contract.COMMAND_CHANNELS``); each
type owns its value codec (:meth:`as_values` / :meth:`from_values`): every value on the
wire is finite, so "no force limit" travels as 0.

**The actuator law** (converter → car). Over one exchange period the car applies, at the
physics rate,

    F_act = clip(g · [y1, y2, ẏ1, ẏ2] + c_e · dz(v_d, v_db), −F_max, +F_max)
    dz(v, v_db) = sign(v) · max(|v| − v_db, 0),      v_d = ẏ2 − ẏ1

F_act acts upward on the body and downward on the wheel (docs/model.md §2.1; the law
is docs/model.md §4.1). The state-feedback gains g carry an active control law (skyhook:
g = [0, 0, −c_sky, 0]); the damping c_e and the dead band v_db carry what the electric
machine does as a damper: F = c_e·v_d is an ideal damper (it absorbs F·v_d = c_e·v_d² ≥ 0),
the dead band is the velocity below which the rectified EMF cannot drive current (the
diode drops, and without a boost converter the battery voltage too).

**The command** (controller → converter): the mode and what it needs, the damping to
emulate (regenerative) or the state-feedback gains and force limit (active).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from regen_graph.contract import COMMAND_CHANNELS, LAW_CHANNELS, Mode


def _to_wire(values: list[float]) -> list[float]:
    """Record values with the last one, the force limit, as it travels: none (inf) is 0."""
    if math.isinf(values[-1]):
        values[-1] = 0.0
    return values


def _from_wire(
    values: Sequence[float], channels: tuple[str, ...], what: str, error: type[ValueError]
) -> list[float]:
    """Record values as floats, their count checked, the force limit's 0 back to none (inf)."""
    if len(values) != len(channels):
        names = ", ".join(channels)
        raise error(f"{what} has {len(channels)} values ({names}), got {len(values)}")
    v = [float(x) for x in values]
    if v[-1] == 0.0:
        v[-1] = math.inf
    return v


class ActuatorLawError(ValueError):
    """An actuator law with a non-physical value."""


@dataclass(frozen=True)
class ActuatorLaw:
    """Force law of the actuator for one exchange period.

    Attributes:
        gains: State-feedback gains on [y1 (N/m), y2 (N/m), ẏ1 (N·s/m), ẏ2 (N·s/m)].
        damping_ns_per_m: Emulated damping c_e (N·s/m), ≥ 0.
        dead_band_mps: Dead band v_db on the damper velocity (m/s), ≥ 0.
        force_limit_n: Saturation F_max (N), > 0 (inf for none).
    """

    gains: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    damping_ns_per_m: float = 0.0
    dead_band_mps: float = 0.0
    force_limit_n: float = math.inf

    def __post_init__(self) -> None:
        if len(self.gains) != 4 or not all(math.isfinite(g) for g in self.gains):
            raise ActuatorLawError(f"gains must be 4 finite numbers, got {self.gains!r}")
        if not (math.isfinite(self.damping_ns_per_m) and self.damping_ns_per_m >= 0.0):
            raise ActuatorLawError(
                f"damping_ns_per_m must be finite and >= 0, got {self.damping_ns_per_m!r}"
            )
        if not (math.isfinite(self.dead_band_mps) and self.dead_band_mps >= 0.0):
            raise ActuatorLawError(
                f"dead_band_mps must be finite and >= 0, got {self.dead_band_mps!r}"
            )
        if not (self.force_limit_n > 0.0) or math.isnan(self.force_limit_n):
            raise ActuatorLawError(f"force_limit_n must be > 0, got {self.force_limit_n!r}")

    @classmethod
    def open_circuit(cls) -> ActuatorLaw:
        """No force: the machine is open (passive fallback)."""
        return cls()

    @classmethod
    def ideal_damper(cls, damping_ns_per_m: float) -> ActuatorLaw:
        """An ideal electric damper F = c·v_d."""
        return cls(damping_ns_per_m=damping_ns_per_m)

    @property
    def is_linear(self) -> bool:
        """True when the law has neither dead band nor saturation."""
        return self.dead_band_mps == 0.0 and math.isinf(self.force_limit_n)

    def as_values(self) -> list[float]:
        """Values in the order of ``contract.LAW_CHANNELS``.

        Messages carry finite numbers only: no force limit travels as 0.
        """
        law = [*self.gains, self.damping_ns_per_m, self.dead_band_mps, self.force_limit_n]
        return _to_wire(law)

    @classmethod
    def from_values(cls, values: Sequence[float]) -> ActuatorLaw:
        """Inverse of :meth:`as_values`."""
        v = _from_wire(values, LAW_CHANNELS, "an actuator law", ActuatorLawError)
        return cls((v[0], v[1], v[2], v[3]), v[4], v[5], v[6])

    def force(self, state: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Actuator force (N) for states [..., 4] = [y1, y2, ẏ1, ẏ2]."""
        x = np.asarray(state, dtype=np.float64)
        v_d = x[..., 3] - x[..., 2]
        dz = np.sign(v_d) * np.maximum(np.abs(v_d) - self.dead_band_mps, 0.0)
        f = x @ np.asarray(self.gains) + self.damping_ns_per_m * dz
        return np.clip(f, -self.force_limit_n, self.force_limit_n)


class CommandError(ValueError):
    """A command with a value outside the contract (mode code, damping, gains, limit)."""


def mode_from_code(code: float) -> Mode:
    """The operating mode from its float code in a command record."""
    if not math.isfinite(code) or abs(code - round(code)) > 1e-6:
        raise CommandError(f"mode code must be one of {[int(m) for m in Mode]}, got {code!r}")
    try:
        return Mode(round(code))
    except ValueError:
        raise CommandError(
            f"mode code must be one of {[int(m) for m in Mode]} "
            f"({', '.join(m.label for m in Mode)}), got {code!r}"
        ) from None


@dataclass(frozen=True)
class Command:
    """The controller's command for the next exchange period (``contract.COMMAND_CHANNELS``).

    Attributes:
        mode: Operating mode.
        target_damping_ns_per_m: Regenerative mode: damping to emulate (N·s/m), >= 0.
        gain_body_position_n_per_m: Active mode: gain on y1 (N/m).
        gain_wheel_position_n_per_m: Active mode: gain on y2 (N/m).
        gain_body_velocity_ns_per_m: Active mode: gain on ẏ1 (N·s/m).
        gain_wheel_velocity_ns_per_m: Active mode: gain on ẏ2 (N·s/m).
        force_limit_n: The controller's own force limit (N), > 0 (inf for none).
    """

    mode: Mode = Mode.PASSIVE
    target_damping_ns_per_m: float = 0.0
    gain_body_position_n_per_m: float = 0.0
    gain_wheel_position_n_per_m: float = 0.0
    gain_body_velocity_ns_per_m: float = 0.0
    gain_wheel_velocity_ns_per_m: float = 0.0
    force_limit_n: float = math.inf

    def __post_init__(self) -> None:
        if not isinstance(self.mode, Mode):
            object.__setattr__(self, "mode", mode_from_code(float(self.mode)))
        c = self.target_damping_ns_per_m
        if not (math.isfinite(c) and c >= 0.0):
            raise CommandError(f"target_damping_ns_per_m must be finite and >= 0, got {c!r}")
        if not all(math.isfinite(g) for g in self.gains):
            raise CommandError(f"state-feedback gains must be finite, got {self.gains!r}")
        if not (self.force_limit_n > 0.0) or math.isnan(self.force_limit_n):
            raise CommandError(
                f"force_limit_n must be > 0 (inf for none), got {self.force_limit_n!r}"
            )

    @property
    def gains(self) -> tuple[float, float, float, float]:
        """Gains on [y1, y2, ẏ1, ẏ2]."""
        return (
            self.gain_body_position_n_per_m,
            self.gain_wheel_position_n_per_m,
            self.gain_body_velocity_ns_per_m,
            self.gain_wheel_velocity_ns_per_m,
        )

    def as_values(self) -> list[float]:
        """Values in the order of ``contract.COMMAND_CHANNELS`` (the mode as its code)."""
        mode = float(int(self.mode))
        return _to_wire([mode, self.target_damping_ns_per_m, *self.gains, self.force_limit_n])

    @classmethod
    def from_values(cls, values: Sequence[float]) -> Command:
        """Inverse of :meth:`as_values`."""
        v = _from_wire(values, COMMAND_CHANNELS, "a command", CommandError)
        return cls(mode_from_code(v[0]), *v[1:])
