"""Quarter-car vehicle parameters: the one place that defines the default vehicle.

The vehicle and its parameters are docs/model.md §2.2.

The vehicle's c1 is the design (passive) suspension damping. In the regenerative car a
mechanical damper of :data:`DEFAULT_MECHANICAL_DAMPING_NS_PER_M` stays in parallel with
the machine, which emulates the rest (the car node, the controller and the reference
loop all take it from here).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

GRAVITY_MPS2: float = 9.80665
"""Standard gravity (m/s²)."""


class VehicleParameterError(ValueError):
    """A non-physical quarter-car parameter."""


@dataclass(frozen=True)
class VehicleParams:
    """Two-degree-of-freedom quarter car.

    Attributes:
        m1: Sprung mass, the body (kg).
        m2: Unsprung mass, wheel and axle (kg).
        k1: Suspension stiffness (N/m).
        k2: Tyre stiffness (N/m).
        c1: Suspension damping (N·s/m).
        c2: Tyre damping (N·s/m).
    """

    m1: float = 343.75
    m2: float = 40.0
    k1: float = 20053.0
    k2: float = 182087.0
    c1: float = 1388.0
    c2: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise VehicleParameterError(
                    f"vehicle parameter {f.name} must be a finite number, got {value!r}"
                )
        for name in ("m1", "m2", "k1", "k2"):
            if getattr(self, name) <= 0.0:
                raise VehicleParameterError(
                    f"vehicle parameter {name} must be > 0, got {getattr(self, name)!r}"
                )
        for name in ("c1", "c2"):
            if getattr(self, name) < 0.0:
                raise VehicleParameterError(
                    f"vehicle parameter {name} must be >= 0, got {getattr(self, name)!r}"
                )

    @property
    def static_tyre_load_n(self) -> float:
        """Static tyre load (m1 + m2)·g (N)."""
        return (self.m1 + self.m2) * GRAVITY_MPS2

    @property
    def natural_frequencies_hz(self) -> tuple[float, float]:
        """Undamped natural frequencies (body, wheel hop) of the two masses on their springs (Hz).

        The roots ω² of m1·m2·ω⁴ − (k1·m2 + (k1 + k2)·m1)·ω² + k1·k2 = 0, taken so that
        nothing overflows before the result does (inf when the frequency is not a double).
        """
        a = self.k1 / self.m1 + (self.k1 + self.k2) / self.m2  # sum of the roots ω²
        b = (self.k1 / self.m1) * (self.k2 / self.m2)  # their product
        if not (math.isfinite(a) and math.isfinite(b)):
            return (math.inf, math.inf) if not math.isfinite(b) else (0.0, math.inf)
        # high root a/2·(1 + √(1 − 4b/a²)), 4b/a² in [0, 1]; the low one is b over it.
        ratio = min(4.0 * (b / a) / a, 1.0)
        high = 0.5 * a * (1.0 + math.sqrt(1.0 - ratio))
        low = b / high
        return (math.sqrt(low) / (2.0 * math.pi), math.sqrt(high) / (2.0 * math.pi))

    def with_damping(self, c1: float) -> VehicleParams:
        """Return a copy with another suspension damping c1 (N·s/m)."""
        return VehicleParams(**{**asdict(self), "c1": c1})

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as a plain dict."""
        return asdict(self)


DEFAULT_VEHICLE = VehicleParams()
"""The default vehicle (docs/model.md §2.2)."""

DEFAULT_MECHANICAL_DAMPING_NS_PER_M = 400.0
"""The mechanical damper in parallel with the machine (N·s/m, ≈ 0.3·c1): with the machine
open (the passive fallback) the car stays damped (body ζ ≈ 0.065, docs/model.md §2.5)."""
