"""The quarter car under a linear actuator law: what the controller predicts with.

Built on :mod:`quarter_car_node.model` (state x = [y1, y2, ẏ1, ẏ2], inputs
u = [y0, ẏ0, F_act]). The linear part of an actuator law (:mod:`regen_graph.wire`),

    F_act = g · x + c_e · v_d = K · x,     K = g + c_e · [0, 0, −1, 1],

closes the loop: A_cl = A + b_F·K, and every output C·x + D·u gains D_F·K. Dead band
and saturation are left out: the controller's predictions are for the linear law.

Road input at speed v for waviness w: one-sided temporal PSD
S(ω) = Φ0 · Ω0^w · v^(w−1) · ω^(−w) on ω ∈ [v·Ω_min, v·Ω_max] (docs/model.md §1.8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from quarter_car_node.model import Output, output_matrices, state_space
from quarter_car_node.vehicle import VehicleParams
from regen_graph.wire import ActuatorLaw
from road_profile_node.iso8608 import DEFAULT_WAVINESS, OMEGA0_RAD_PER_M

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

DAMPER_ROW = np.array([0.0, 0.0, -1.0, 1.0])
"""v_d = ẏ2 − ẏ1 as a row on the state."""

TOTAL_FORCE = "total_force"
"""m1·ÿ1 + m2·ÿ2 (N): what the two accelerometers give of the tyre force; it equals
−(dynamic tyre load), because the actuator and suspension forces are internal."""


class PlantError(ValueError):
    """A linear law or a request that the closed-loop model cannot take."""


@dataclass(frozen=True)
class LinearLaw:
    """The linear part of an actuator law: F_act = g · x + c_e · v_d.

    Attributes:
        gains: g on [y1 (N/m), y2 (N/m), ẏ1 (N·s/m), ẏ2 (N·s/m)].
        damping_ns_per_m: c_e (N·s/m).
    """

    gains: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    damping_ns_per_m: float = 0.0

    @classmethod
    def of(cls, law: ActuatorLaw) -> LinearLaw:
        """The linear part of an actuator law (dead band and saturation dropped)."""
        return cls(tuple(float(g) for g in law.gains), float(law.damping_ns_per_m))  # type: ignore[arg-type]

    @property
    def row(self) -> FloatArray:
        """K, the total state feedback (4,)."""
        return np.asarray(self.gains, dtype=np.float64) + self.damping_ns_per_m * DAMPER_ROW


class ClosedLoop:
    """The quarter car with a mechanical damper and a linear actuator law."""

    def __init__(
        self, vehicle: VehicleParams, mechanical_damping_ns_per_m: float, law: LinearLaw
    ) -> None:
        """Build the closed-loop matrices.

        Args:
            vehicle: Vehicle parameters.
            mechanical_damping_ns_per_m: The car's mechanical damper c (N·s/m).
            law: Linear actuator law.

        Raises:
            PlantError: if the closed loop is unstable.
        """
        self.vehicle = vehicle
        self.law = law
        ss = state_space(vehicle, mechanical_damping_ns_per_m)
        self.damping_ns_per_m = ss.damping_ns_per_m
        K = law.row
        self.K = K
        self.A = ss.A + np.outer(ss.B[:, 2], K)
        self.b_road = ss.B[:, 0].copy()
        self.b_rate = ss.B[:, 1].copy()
        eig = np.linalg.eigvals(self.A)
        if float(np.max(eig.real)) >= -1e-9 * float(np.max(np.abs(eig))):
            raise PlantError(
                f"the law g={law.gains}, c_e={law.damping_ns_per_m} N·s/m makes the quarter car "
                f"unstable (eigenvalues {np.round(eig, 3).tolist()})"
            )

    def output(self, name: str) -> tuple[FloatArray, FloatArray]:
        """(C, D) of an output y = C·x + D·[y0, ẏ0] in closed loop.

        ``name`` is an :class:`quarter_car_node.model.Output` value, ``"actuator_force"``
        (F_act, N) or :data:`TOTAL_FORCE`.
        """
        if name == "actuator_force":
            return self.K.copy(), np.zeros(2)
        if name == TOTAL_FORCE:
            C1, D1 = self.output(Output.BODY_ACCELERATION.value)
            C2, D2 = self.output(Output.WHEEL_ACCELERATION.value)
            return self.vehicle.m1 * C1 + self.vehicle.m2 * C2, self.vehicle.m1 * D1 + (
                self.vehicle.m2 * D2
            )
        C, D = output_matrices(self.vehicle, name, self.damping_ns_per_m)
        return C + D[2] * self.K, D[:2].copy()

    def road_response(
        self, name: str, omega_rad_s: npt.ArrayLike, hold_dt_s: float | None = None
    ) -> ComplexArray:
        """H(jω) from the road elevation Y0 to an output (output unit per m).

        Args:
            name: The output (see :meth:`output`).
            omega_rad_s: Angular frequencies ω (rad/s).
            hold_dt_s: None for the continuous system. A time step Δt (s) for the
                sampled system of :mod:`quarter_car_node.integrator`, whose road between
                samples is a straight line: the state then sees the road through the hold
                (× sinc²(ω·Δt/2π) below the Nyquist rate), the output's direct term takes
                the road sample itself, and the road rate is the backward difference over
                the step, (1 − e^(−jωΔt))/Δt instead of jω.
        """
        omega = np.asarray(omega_rad_s, dtype=np.float64).reshape(-1)
        C, D = self.output(name)
        s = 1j * omega
        b = self.b_road[None, :] + s[:, None] * self.b_rate[None, :]
        m = s[:, None, None] * np.eye(4)[None, :, :] - self.A[None, :, :]
        x = np.linalg.solve(m, b[:, :, None])[:, :, 0]
        if hold_dt_s is None:
            return np.asarray(x @ C + D[0] + s * D[1], dtype=np.complex128)
        hold = np.sinc(omega * hold_dt_s / (2.0 * math.pi)) ** 2
        rate = (1.0 - np.exp(-s * hold_dt_s)) / hold_dt_s
        return np.asarray((x @ C) * hold + D[0] + rate * D[1], dtype=np.complex128)


def road_psd_per_phi0(
    omega_rad_s: npt.ArrayLike,
    speed_mps: float,
    waviness: float = DEFAULT_WAVINESS,
    band_rad_per_m: tuple[float, float] = (0.01, 100.0),
) -> FloatArray:
    """One-sided temporal road PSD per unit Φ0 (m²/(rad/s) per m³/rad) at a speed.

    Zero outside the road band [v·Ω_min, v·Ω_max].
    """
    if not (math.isfinite(speed_mps) and speed_mps > 0.0):
        raise PlantError(f"speed must be > 0 m/s, got {speed_mps!r}")
    omega = np.asarray(omega_rad_s, dtype=np.float64)
    spatial = omega / speed_mps
    inside = (spatial >= band_rad_per_m[0]) & (spatial <= band_rad_per_m[1])
    with np.errstate(divide="ignore"):
        psd = (spatial / OMEGA0_RAD_PER_M) ** (-waviness) / speed_mps
    return np.where(inside, psd, 0.0)


def frequency_grid(
    speed_mps: float,
    band_rad_per_m: tuple[float, float] = (0.01, 100.0),
    nyquist_rad_s: float = math.inf,
    points: int = 4000,
) -> FloatArray:
    """A log-spaced ω grid (rad/s) over the road band at a speed, cut at the Nyquist rate."""
    lo = speed_mps * band_rad_per_m[0]
    hi = min(speed_mps * band_rad_per_m[1], nyquist_rad_s)
    return np.logspace(math.log10(lo), math.log10(hi), points)
