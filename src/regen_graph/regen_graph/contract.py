"""The graph's pure facts: operating modes, channel layouts, node names, blocks (no rclpy).

The pure cores import these from here; :mod:`regen_graph.graph` adds the ROS side
(topics, message types, QoS, codecs) and re-exports them.

*Signal blocks.* Time series that cross the loop travel as blocks of samples: block k
starts at t_k (its stamp) and holds the samples taken at t_k + dt, ..., t_k + N·dt (it
covers the half-open (t_k, t_k + N·dt]); :class:`Block` is a decoded one.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

# --------------------------------------------------------------------------- labels

E = TypeVar("E", bound=enum.Enum)


def parse_label(
    cls: type[E],
    label: str | E,
    what: str,
    error: type[ValueError] = ValueError,
    aliases: Mapping[str, str] | None = None,
) -> E:
    """The member of an enum that a label names: its value, or its name for a non-text one.

    Case, surrounding blanks, dashes and inner spaces (as underscores) do not matter.

    Args:
        cls: The enum.
        label: The label (or already a member).
        what: What the enum is, for the error ("mode", "strategy").
        error: The error to raise.
        aliases: Other labels → the label they stand for (``regen`` → ``regenerative``).

    Raises:
        ValueError: (``error``) no member has that label; the message lists the allowed ones.
    """
    if isinstance(label, cls):
        return label
    key = str(label).strip().lower().replace("-", "_").replace(" ", "_")
    key = (aliases or {}).get(key, key)
    names = {str(m.value) if isinstance(m.value, str) else m.name.lower(): m for m in cls}
    if key in names:
        return names[key]
    others = {v: k for k, v in (aliases or {}).items()}
    allowed = ", ".join(f"{n} ({others[n]})" if n in others else n for n in names)
    raise error(f"unknown {what} {label!r}: allowed are {allowed}")


# --------------------------------------------------------------------------- modes


class Mode(enum.IntEnum):
    """Operating mode of the regenerative active suspension (docs/model.md §4.3)."""

    PASSIVE = 0
    """Machine open: only the mechanical damper acts."""
    REGENERATIVE = 1
    """Power flows from the suspension to the battery."""
    ACTIVE = 2
    """The machine draws power from the battery to make a commanded force."""

    @property
    def label(self) -> str:
        """Lower-case name used on ``/harvest/mode`` and in parameters."""
        return _MODE_LABELS[self]  # (by the code: an enum's hash is Python code)

    @classmethod
    def from_label(cls, label: str) -> Mode:
        """Parse a mode name (``passive``, ``regenerative``/``regen``, ``active``)."""
        return parse_label(cls, label, "mode", aliases={"regen": "regenerative"})


PASSIVE, REGENERATIVE, ACTIVE = Mode.PASSIVE, Mode.REGENERATIVE, Mode.ACTIVE
"""The modes as module constants, for code that runs once a block: on CPython 3.11 an enum
member's lookup on its class (``Mode.ACTIVE``) costs about 0.1 µs, a global's a tenth of
that (the enum metaclass's ``__getattr__`` takes every class attribute off the fast path;
CPython 3.12 dropped it)."""

_MODE_LABELS = tuple(m.name.lower() for m in Mode)
assert all(_MODE_LABELS[m] == m.name.lower() for m in Mode)  # the codes are 0, 1, 2


# --------------------------------------------------------------------------- loop topics

ROAD_TOPIC = "/road/profile"
STATE_TOPIC = "/suspension/state"
LAW_TOPIC = "/actuator/law"
COMMAND_TOPIC = "/harvest/command"
BATTERY_TOPIC = "/battery/state"
"""The names of the loop's topics (:mod:`regen_graph.graph` gives them types and QoS); the
pure stages name their inputs by them, so a refusal names the topic."""

RECORD_RELEASED_NS = (2**31 - 1) * 1_000_000_000
"""The progress a recorder reports on ``record/progress`` once it has stopped recording (a
full disk): the road no longer waits for it."""

# --------------------------------------------------------------------------- channels

TIME_OFFSET_FIELD = "time_offset_ns"
"""The first field of every block: each sample's time after the block's start (ns)."""

ROAD_CHANNELS: tuple[str, ...] = (
    "elevation_m",  # y0, road elevation under the wheel
    "elevation_rate_mps",  # dy0/dt = v * slope
    "slope",  # dy0/ds (m/m)
    "distance_m",  # s, distance travelled
    "speed_mps",  # v, vehicle speed
)

STATE_CHANNELS: tuple[str, ...] = (
    "body_position_m",  # y1
    "wheel_position_m",  # y2
    "body_velocity_mps",  # dy1/dt
    "wheel_velocity_mps",  # dy2/dt
    "body_acceleration_mps2",  # d2y1/dt2 (dynamic, gravity not included)
    "wheel_acceleration_mps2",  # d2y2/dt2
    "road_elevation_m",  # y0
    "suspension_travel_m",  # y1 - y2
    "tyre_deflection_m",  # y2 - y0
    "damper_velocity_mps",  # v_d = dy2/dt - dy1/dt (compression positive)
    "mechanical_damper_force_n",  # c_mech * v_d, on the body
    "actuator_force_n",  # F_act, on the body (+), on the wheel (-)
    "dynamic_tyre_load_n",  # k2 (y2 - y0) + c2 (dy2/dt - dy0/dt)
    "damper_power_w",  # (mechanical force + actuator force) * v_d, absorbed from the motion
    "actuator_power_w",  # F_act * v_d: > 0 the machine absorbs (harvests), < 0 it drives
    "speed_mps",  # vehicle speed (copied from the road block), for the controller
)

LAW_CHANNELS: tuple[str, ...] = (
    "gain_body_position_n_per_m",
    "gain_wheel_position_n_per_m",
    "gain_body_velocity_ns_per_m",
    "gain_wheel_velocity_ns_per_m",
    "damping_ns_per_m",
    "dead_band_mps",
    "force_limit_n",
)
"""The actuator force law for one exchange period, applied by the car at the physics rate:

    F_act = clip(g · [y1, y2, ẏ1, ẏ2] + c_e · dz(v_d, v_db), ±F_max)
    dz(v, v_db) = sign(v) · max(|v| − v_db, 0)

The gains g carry the active control law (skyhook, LQR); c_e and the dead band v_db
carry what the electric machine and converter do as a damper (the rectifier's diode
drops, and without the boost converter the battery's dead zone). Every value on the wire
is finite: ``force_limit_n`` = 0 means no limit."""

COMMAND_CHANNELS: tuple[str, ...] = (
    "mode",  # Mode code
    "target_damping_ns_per_m",  # regenerative mode: the damping to emulate
    "gain_body_position_n_per_m",  # active mode: state feedback gains
    "gain_wheel_position_n_per_m",
    "gain_body_velocity_ns_per_m",
    "gain_wheel_velocity_ns_per_m",
    "force_limit_n",  # the controller's own force limit (the converter may lower it)
)

CONVERTER_CHANNELS: tuple[str, ...] = (
    "mode",
    "duty_cycle",
    "emulated_damping_ns_per_m",
    "machine_current_a",  # block mean of |i|
    "rectified_voltage_v",  # block mean
    "mechanical_power_w",  # F_act * v_d, block mean
    "coil_loss_w",
    "rectifier_loss_w",
    "switch_loss_w",
    "converter_loss_w",
    "battery_internal_loss_w",
    "harvested_power_w",  # into the battery's EMF (stored), block mean; < 0 when driving
    "battery_current_a",  # block mean, > 0 charging
)

ROUGHNESS_CHANNELS: tuple[str, ...] = (
    "phi0_m3_per_rad",
    "class_index",  # 0 = A ... 7 = H
    "valid",  # 1 once the window is full
)


NODE_NAMES: tuple[str, ...] = (
    "road_profile_node",
    "quarter_car_node",
    "harvest_controller",
    "boost_converter_node",
)


_MAX_OFFSET_NS = float(2**62)
"""Sample time offsets are ns in a float64; beyond this their int64 sum with the stamp
would overflow (146 years; a block spans a fraction of a second)."""


class MessageContentError(ValueError):
    """A message that does not follow the contract (channels, sizes, non-finite values)."""


@dataclass(frozen=True)
class Block:
    """A decoded signal block.

    Attributes:
        start_ns: t_k, the sim time at the start of the block (ns).
        times_ns: Absolute sample times (ns), t_k + dt ... t_k + N·dt.
        channels: Channel names, in the order of the data's columns.
        data: Samples, shape (N, len(channels)).
    """

    start_ns: int
    times_ns: npt.NDArray[np.int64]
    channels: tuple[str, ...]
    data: npt.NDArray[np.float64]

    @property
    def end_ns(self) -> int:
        """Sim time of the last sample, the end of the block (ns)."""
        return int(self.times_ns[-1])

    @property
    def sample_ns(self) -> int:
        """Spacing of the samples (ns)."""
        return int(self.times_ns[0]) - self.start_ns

    @classmethod
    def from_table(
        cls, start_ns: int, channels: tuple[str, ...], table: npt.NDArray[np.float64]
    ) -> Block:
        """The block of a table (time offsets in ns, then the channels), as it travels.

        Raises:
            MessageContentError: a non-finite value (naming its channels) or no sample.
        """
        finite = np.isfinite(table)
        if not finite.all():
            names = (TIME_OFFSET_FIELD, *channels)
            bad = sorted({names[j] for j in np.argwhere(~finite)[:, 1]})
            raise MessageContentError(f"non-finite values in channels {', '.join(bad)}")
        if table.shape[0] == 0:
            raise MessageContentError("a block needs at least one sample")
        if np.any(np.abs(table[:, 0]) >= _MAX_OFFSET_NS):  # ns that int64 cannot hold
            raise MessageContentError(f"{TIME_OFFSET_FIELD} beyond ±2⁶² ns")
        return cls(start_ns, start_ns + table[:, 0].astype(np.int64), channels, table[:, 1:])

    def column(self, name: str) -> npt.NDArray[np.float64]:
        """One channel's samples."""
        try:
            return self.data[:, self.channels.index(name)]
        except ValueError:
            raise MessageContentError(
                f"block has no channel {name!r}; it has {', '.join(self.channels)}"
            ) from None
