"""ISO 8608 road classes: the one place that defines them.

Φ0 is the displacement PSD at the reference angular wavenumber Ω0 = 1 rad/m, in
m³/rad (docs/model.md §1.2). The geometric-mean Φ0 of class A is 1e-6 m³/rad and every class
after it is four times rougher; a class spans a factor 2 either side of its mean.
"""

from __future__ import annotations

import math

OMEGA0_RAD_PER_M: float = 1.0
"""Reference angular wavenumber Ω0 (rad/m)."""

DEFAULT_WAVINESS: float = 2.0
"""Default waviness w (dimensionless)."""

CLASS_LETTERS: tuple[str, ...] = ("A", "B", "C", "D", "E", "F", "G", "H")

ROAD_CLASS_PHI0: dict[str, float] = {
    letter: 1e-6 * 4.0**i for i, letter in enumerate(CLASS_LETTERS)
}
"""Geometric-mean Φ0 of each class (m³/rad)."""


class RoadClassError(ValueError):
    """An unknown ISO 8608 class letter or an invalid Φ0."""


def phi0_for_class(letter: str) -> float:
    """Return the geometric-mean Φ0 (m³/rad) of an ISO 8608 class letter.

    Args:
        letter: One of A-H (case-insensitive).

    Raises:
        RoadClassError: if the letter is not an ISO 8608 class.
    """
    key = str(letter).strip().upper()
    if key not in ROAD_CLASS_PHI0:
        raise RoadClassError(
            f"unknown road class {letter!r}: allowed are {', '.join(CLASS_LETTERS)}"
        )
    return ROAD_CLASS_PHI0[key]


def class_limits(letter: str) -> tuple[float, float]:
    """Return the (lower, upper) Φ0 limits (m³/rad) of a class: a factor 2 around its mean.

    Class A has no lower limit (0) and class H no upper limit (inf).
    """
    mean = phi0_for_class(letter)
    lower = 0.0 if letter.upper() == "A" else mean / 2.0
    upper = math.inf if letter.upper() == "H" else mean * 2.0
    return lower, upper


def classify_phi0(phi0: float) -> str:
    """Return the ISO 8608 class letter whose limits contain Φ0 (m³/rad).

    Raises:
        RoadClassError: if Φ0 is not a positive finite number.
    """
    if not (isinstance(phi0, (int, float)) and math.isfinite(phi0) and phi0 > 0.0):
        raise RoadClassError(f"phi0 must be a positive finite number (m³/rad), got {phi0!r}")
    return CLASS_LETTERS[class_index(phi0)]


def class_index(phi0: float) -> int:
    """The index in ``CLASS_LETTERS`` (0 = A) of :func:`classify_phi0`'s class.

    For a caller that has checked Φ0 (a positive finite number, m³/rad): a controller
    classifies its estimate every block.
    """
    # (math.log(x, 4.0) is log(x) / log(4.0), to the bit; the log of 4 is taken once)
    index = math.floor(math.log(phi0 / 1e-6) / _LOG_4 + 0.5)
    return 0 if index < 0 else (_LAST_CLASS if index > _LAST_CLASS else index)


_LOG_4 = math.log(4.0)
_LAST_CLASS = len(CLASS_LETTERS) - 1


def resolve_phi0(road_class: str | None, phi0: float | None) -> float:
    """Return Φ0 (m³/rad) from a class letter or an explicit value (exactly one given)."""
    if (road_class is None or road_class == "") == (phi0 is None):
        raise RoadClassError("give exactly one of a road class letter or phi0")
    if phi0 is not None:
        if not (math.isfinite(phi0) and phi0 > 0.0):
            raise RoadClassError(f"phi0 must be a positive finite number (m³/rad), got {phi0!r}")
        return float(phi0)
    assert road_class is not None
    return phi0_for_class(road_class)


N0_CYCLES_PER_M: float = 0.1
"""Reference spatial frequency n0 of ISO 8608's own statement of the classes (cycles/m)."""


def gd_n0_from_phi0(phi0: float, waviness: float = DEFAULT_WAVINESS) -> float:
    """ISO 8608's Gd(n0) (m³, n0 = 0.1 cycles/m) of a road with Φ0 (m³/rad) and waviness w.

    Φ(Ω) = Gd(n)/(2π) at n = Ω/(2π) (docs/model.md §1.2), so
    Gd(n0) = 2π·Φ0·(2π·n0/Ω0)^(−w); for class A (Φ0 = 1e-6 m³/rad, w = 2) that is
    15.9e-6 m³, ISO's 16e-6.
    """
    return (
        2.0 * math.pi * phi0 * (2.0 * math.pi * N0_CYCLES_PER_M / OMEGA0_RAD_PER_M) ** (-waviness)
    )


def phi0_from_gd_n0(gd_n0: float, waviness: float = DEFAULT_WAVINESS) -> float:
    """Φ0 (m³/rad) of a road given ISO 8608's Gd(n0) (m³, n0 = 0.1 cycles/m); see above."""
    return gd_n0 / gd_n0_from_phi0(1.0, waviness)
