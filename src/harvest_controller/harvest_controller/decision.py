"""Mode decision: road roughness, battery state of charge and preference decide the mode.

The decision is made once per exchange period from three inputs, each first reduced to
a discrete level with hysteresis so that noise on a threshold cannot make it chatter:

* **battery band** from the state of charge (SOC): ``full`` at or above the charge
  ceiling (no regenerative charging), ``low`` at or below the floor (no active power),
  ``normal`` in between. A band is left only once the SOC is ``soc_hysteresis`` back
  inside (below ``soc_ceiling − soc_hysteresis``, above ``soc_floor + soc_hysteresis``).
* **road level** from the roughness estimate: ``unknown`` until the estimator's window is
  full, then ``rough`` once Φ0 ≥ ``rough_on_phi0`` and ``smooth`` again only once
  Φ0 ≤ ``rough_off_phi0`` (< ``rough_on_phi0``); in between it keeps its level.
* **preference** of the user: ``battery_saving``, ``comfort`` or ``handling``.

The decision table (:func:`table_mode`), one row per case; *any* matches every level:

| row | preference | battery band | road level | mode |
|---|---|---|---|---|
| 1 | battery_saving | low or normal | any | regenerative |
| 2 | battery_saving | full | any | passive |
| 3 | comfort or handling | low | any | regenerative |
| 4 | comfort or handling | normal | unknown or smooth | regenerative |
| 5 | comfort or handling | normal | rough | active |
| 6 | comfort or handling | full | any | active |

Why, by row: (1) harvest, with the damping that harvests most; (2) the battery cannot
take charge and active control would spend it: machine open; (3) no active power below
the floor: recharge, with the preference's damping; (4) the damped car rides well enough
on a smooth road: harvest with the preference's damping; (5) a rough road: control the
body (comfort) or the tyre load (handling), drawing from the battery; (6) the battery
cannot take charge: spend the surplus on control.

Dwell: a mode change that only the road level asks for waits until the current mode has
been held ``min_dwell_s``. A change that the battery band or the preference forces (the
current mode is no longer allowed by the table at the road level it was chosen on)
happens at once: the limits of the battery are constraints, not wishes, and a new
preference is the user's explicit request.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from regen_graph.contract import ACTIVE, PASSIVE, REGENERATIVE, Mode, parse_label


class DecisionError(ValueError):
    """An invalid decision parameter, preference or input."""


class Preference(enum.Enum):
    """What the user asks the suspension to favour."""

    BATTERY_SAVING = "battery_saving"
    COMFORT = "comfort"
    HANDLING = "handling"

    # Members are singletons compared by identity: hashed by it too (C code; an Enum's own
    # hash is Python code, and the controller looks its command up by preference every
    # block).
    __hash__ = object.__hash__

    @classmethod
    def from_label(cls, label: str | Preference) -> Preference:
        """Parse a preference name (``battery_saving``, ``comfort``, ``handling``).

        Raises:
            DecisionError: if the name is not one of them.
        """
        return parse_label(cls, label, "preference", DecisionError)


class BatteryBand(enum.Enum):
    """The state of charge reduced to the limits that matter for the mode."""

    LOW = "low"
    NORMAL = "normal"
    FULL = "full"


class RoadLevel(enum.Enum):
    """The roughness estimate reduced to what matters for the mode."""

    UNKNOWN = "unknown"
    SMOOTH = "smooth"
    ROUGH = "rough"


@dataclass(frozen=True)
class DecisionParams:
    """Thresholds, hysteresis and dwell of the mode decision.

    Attributes:
        soc_ceiling: SOC (0-1) at or above which regenerative charging stops.
        soc_floor: SOC (0-1) at or below which no active power is drawn.
        soc_hysteresis: SOC margin (0-1) to re-enter the normal band.
        rough_on_phi0: Φ0 (m³/rad) at or above which the road is rough (default the
            C/D class limit, 32e-6).
        rough_off_phi0: Φ0 (m³/rad) at or below which a rough road is smooth again
            (default the mean of class C, 16e-6).
        min_dwell_s: Minimum time (s) in a mode before the road may change it.
    """

    soc_ceiling: float = 0.95
    soc_floor: float = 0.20
    soc_hysteresis: float = 0.05
    rough_on_phi0: float = 32e-6
    rough_off_phi0: float = 16e-6
    min_dwell_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("soc_ceiling", "soc_floor", "soc_hysteresis"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise DecisionError(f"{name} must be in [0, 1], got {value!r}")
        if not (self.soc_floor + self.soc_hysteresis < self.soc_ceiling - self.soc_hysteresis):
            raise DecisionError(
                f"soc_floor + soc_hysteresis ({self.soc_floor} + {self.soc_hysteresis}) must "
                f"be below soc_ceiling − soc_hysteresis ({self.soc_ceiling} − "
                f"{self.soc_hysteresis}) so that the normal band is not empty"
            )
        for name in ("rough_on_phi0", "rough_off_phi0"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise DecisionError(f"{name} must be > 0 m³/rad, got {value!r}")
        if not self.rough_off_phi0 < self.rough_on_phi0:
            raise DecisionError(
                f"rough_off_phi0 ({self.rough_off_phi0!r}) must be below rough_on_phi0 "
                f"({self.rough_on_phi0!r}): that gap is the hysteresis"
            )
        if not (math.isfinite(self.min_dwell_s) and self.min_dwell_s >= 0.0):
            raise DecisionError(f"min_dwell_s must be >= 0 s, got {self.min_dwell_s!r}")


# The members the functions below compare with, as module constants: they run once a
# block (see regen_graph.contract.ACTIVE on enum lookups in CPython 3.11).
_FULL, _LOW, _NORMAL = BatteryBand.FULL, BatteryBand.LOW, BatteryBand.NORMAL
_UNKNOWN, _ROUGH, _SMOOTH = RoadLevel.UNKNOWN, RoadLevel.ROUGH, RoadLevel.SMOOTH
_BATTERY_SAVING = Preference.BATTERY_SAVING


def classify_battery(
    soc: float, previous: BatteryBand | None, params: DecisionParams
) -> BatteryBand:
    """Battery band of a state of charge, with hysteresis around the previous band.

    Args:
        soc: State of charge (0-1).
        previous: The band at the last decision (None: no memory, plain thresholds).
        params: Thresholds.

    Raises:
        DecisionError: if the SOC is not a number in [0, 1].
    """
    if not (math.isfinite(soc) and 0.0 <= soc <= 1.0):
        raise DecisionError(f"soc must be in [0, 1], got {soc!r}")
    if soc >= params.soc_ceiling:
        return _FULL
    if soc <= params.soc_floor:
        return _LOW
    if previous is _FULL and soc >= params.soc_ceiling - params.soc_hysteresis:
        return _FULL
    if previous is _LOW and soc <= params.soc_floor + params.soc_hysteresis:
        return _LOW
    return _NORMAL


def classify_road(
    phi0: float, valid: bool, previous: RoadLevel | None, params: DecisionParams
) -> RoadLevel:
    """Road level of a roughness estimate, with hysteresis around the previous level.

    Args:
        phi0: Estimated Φ0 (m³/rad); ignored when not valid.
        valid: True once the estimate's window is full.
        previous: The level at the last decision (None or unknown: no memory; a value
            between the thresholds then counts as smooth).
        params: Thresholds.
    """
    if not valid or not math.isfinite(phi0):
        return _UNKNOWN
    if phi0 >= params.rough_on_phi0:
        return _ROUGH
    if phi0 <= params.rough_off_phi0:
        return _SMOOTH
    return _ROUGH if previous is _ROUGH else _SMOOTH


def table_mode(preference: Preference, battery: BatteryBand, road: RoadLevel) -> Mode:
    """The decision table of the module docstring (stateless)."""
    if preference is _BATTERY_SAVING:
        return PASSIVE if battery is _FULL else REGENERATIVE  # rows 2, 1
    if battery is _LOW:
        return REGENERATIVE  # row 3
    if battery is _FULL:
        return ACTIVE  # row 6
    return ACTIVE if road is _ROUGH else REGENERATIVE  # rows 5, 4


def table_row(preference: Preference, battery: BatteryBand, road: RoadLevel) -> int:
    """The number of the row of the decision table that applies (1-6)."""
    if preference is _BATTERY_SAVING:
        return 2 if battery is _FULL else 1
    if battery is _LOW:
        return 3
    if battery is _FULL:
        return 6
    return 5 if road is _ROUGH else 4


class ModeDecider:
    """The stateful decision: hysteresis on the levels and the minimum dwell on the mode."""

    def __init__(
        self,
        params: DecisionParams,
        preference: Preference,
        initial_mode: Mode = Mode.REGENERATIVE,
        start_time_s: float = 0.0,
    ) -> None:
        """Start in a mode.

        Args:
            params: Thresholds, hysteresis and dwell.
            preference: The user's preference.
            initial_mode: The mode held until the first decision.
            start_time_s: Time (s) the initial mode starts (the dwell counts from it).
        """
        self.params = params
        self.preference = Preference.from_label(preference)
        self.mode = Mode(initial_mode)
        self.mode_since_s = float(start_time_s)
        self.battery: BatteryBand | None = None
        self.road: RoadLevel | None = None
        self._decided_road = RoadLevel.UNKNOWN
        self.switches = 0

    def set_preference(self, preference: Preference | str) -> None:
        """Change the preference; it takes effect (at once) at the next :meth:`update`."""
        self.preference = Preference.from_label(preference)

    def update(self, t_s: float, phi0: float, valid: bool, soc: float) -> Mode:
        """Decide the mode for the next exchange period.

        Args:
            t_s: Time of the decision (s), non-decreasing.
            phi0: Estimated Φ0 (m³/rad).
            valid: Whether the estimate is valid (window full).
            soc: Battery state of charge (0-1).

        Returns:
            The mode, also held in :attr:`mode`.
        """
        p = self.params
        battery = self.battery = classify_battery(soc, self.battery, p)
        road = self.road = classify_road(phi0, valid, self.road, p)
        decided = self._decided_road
        forced = table_mode(self.preference, battery, decided)
        # (the table is a function: the road decided on gives the mode it gave)
        wanted = forced if road is decided else table_mode(self.preference, battery, road)
        if forced != self.mode:
            # Battery band or preference: the current mode is no longer allowed.
            self._switch(wanted, t_s)
        elif wanted != self.mode:
            if t_s - self.mode_since_s >= self.params.min_dwell_s - 1e-9:
                self._switch(wanted, t_s)
        else:
            self._decided_road = self.road
        return self.mode

    def _switch(self, mode: Mode, t_s: float) -> None:
        if mode != self.mode:
            self.switches += 1
            self.mode_since_s = float(t_s)
        self.mode = mode
        assert self.road is not None
        self._decided_road = self.road
