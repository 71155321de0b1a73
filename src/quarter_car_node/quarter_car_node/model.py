"""Linear model of the two-degree-of-freedom quarter car (docs/model.md §2).

State x = [y1, y2, ẏ1, ẏ2] (body and wheel displacement (m), velocity (m/s)), inputs
u = [y0, ẏ0, F_act] (road elevation (m), road elevation rate (m/s), actuator force (N),
upward on the body and downward on the wheel):

    m1·ÿ1 = −k1·(y1 − y2) − c·(ẏ1 − ẏ2) + F_act
    m2·ÿ2 =  k1·(y1 − y2) + c·(ẏ1 − ẏ2) − k2·(y2 − y0) − c2·(ẏ2 − ẏ0) − F_act

where c is the mechanical suspension damping (the vehicle's c1 unless given otherwise:
the simulator's graph lets the electric machine emulate all or part of it).

Everything here is linear algebra on the vehicle's parameters: the state-space matrices,
the output matrices of every signal the simulator publishes, transfer-function
polynomials (general c2), frequency responses and the modes (natural frequencies and
damping ratios from the eigenvalues).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParameterError, VehicleParams

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

STATE_NAMES: tuple[str, ...] = ("y1", "y2", "y1_dot", "y2_dot")
"""Order of the state vector."""

INPUT_NAMES: tuple[str, ...] = ("y0", "y0_dot", "f_act")
"""Order of the input vector."""


class ModelError(ValueError):
    """A request the quarter-car model cannot answer (unknown output, bad frequency)."""


class Output(enum.StrEnum):
    """Signals of the quarter car that are linear in the state and the inputs."""

    BODY_POSITION = "body_position"
    """y1 (m)."""
    WHEEL_POSITION = "wheel_position"
    """y2 (m)."""
    BODY_VELOCITY = "body_velocity"
    """ẏ1 (m/s)."""
    WHEEL_VELOCITY = "wheel_velocity"
    """ẏ2 (m/s)."""
    BODY_ACCELERATION = "body_acceleration"
    """ÿ1 (m/s²), dynamic (gravity not included)."""
    WHEEL_ACCELERATION = "wheel_acceleration"
    """ÿ2 (m/s²)."""
    SUSPENSION_TRAVEL = "suspension_travel"
    """y1 − y2 (m)."""
    TYRE_DEFLECTION = "tyre_deflection"
    """y2 − y0 (m)."""
    DYNAMIC_TYRE_LOAD = "dynamic_tyre_load"
    """k2·(y2 − y0) + c2·(ẏ2 − ẏ0) (N)."""
    DAMPER_VELOCITY = "damper_velocity"
    """v_d = ẏ2 − ẏ1 (m/s), compression positive."""

    @classmethod
    def parse(cls, name: str | Output) -> Output:
        """Return the output named ``name``.

        Raises:
            ModelError: if the name is not one of the outputs.
        """
        try:
            return cls(str(name))
        except ValueError:
            allowed = ", ".join(o.value for o in cls)
            raise ModelError(
                f"unknown quarter-car output {name!r}: allowed are {allowed}"
            ) from None


@dataclass(frozen=True)
class StateSpace:
    """ẋ = A·x + B·u with u = [y0, ẏ0, F_act] (see the module docstring).

    Attributes:
        vehicle: The vehicle the matrices belong to.
        damping_ns_per_m: The mechanical suspension damping c used in A (N·s/m).
        A: State matrix (4 × 4).
        B: Input matrix (4 × 3).
    """

    vehicle: VehicleParams
    damping_ns_per_m: float
    A: FloatArray
    B: FloatArray

    def output(self, name: str | Output) -> tuple[FloatArray, FloatArray]:
        """Return (C, D), shapes (4,) and (3,), with output = C·x + D·u."""
        return output_matrices(self.vehicle, name, self.damping_ns_per_m)


def _damping(vehicle: VehicleParams, damping_ns_per_m: float | None) -> float:
    if damping_ns_per_m is None:
        return vehicle.c1
    c = float(damping_ns_per_m)
    if not (math.isfinite(c) and c >= 0.0):
        raise VehicleParameterError(
            f"mechanical damping must be finite and >= 0 (N·s/m), got {damping_ns_per_m!r}"
        )
    return c


def state_space(
    vehicle: VehicleParams = DEFAULT_VEHICLE, damping_ns_per_m: float | None = None
) -> StateSpace:
    """Return the state-space matrices of the quarter car.

    Args:
        vehicle: Vehicle parameters.
        damping_ns_per_m: Mechanical suspension damping c (N·s/m); the vehicle's c1 if None.

    Raises:
        VehicleParameterError: if the damping is negative or not finite.
    """
    c = _damping(vehicle, damping_ns_per_m)
    m1, m2, k1, k2, c2 = vehicle.m1, vehicle.m2, vehicle.k1, vehicle.k2, vehicle.c2
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-k1 / m1, k1 / m1, -c / m1, c / m1],
            [k1 / m2, -(k1 + k2) / m2, c / m2, -(c + c2) / m2],
        ]
    )
    B = np.array(
        [
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0 / m1],
            [k2 / m2, c2 / m2, -1.0 / m2],
        ]
    )
    return StateSpace(vehicle, c, A, B)


def output_matrices(
    vehicle: VehicleParams, name: str | Output, damping_ns_per_m: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """Return (C, D), shapes (4,) and (3,), such that the output is C·x + D·u.

    Args:
        vehicle: Vehicle parameters.
        name: One of :class:`Output`.
        damping_ns_per_m: Mechanical suspension damping (N·s/m); the vehicle's c1 if None.

    Raises:
        ModelError: if the output is unknown.
    """
    out = Output.parse(name)
    zero_c, zero_d = np.zeros(4), np.zeros(3)
    if out in (
        Output.BODY_POSITION,
        Output.WHEEL_POSITION,
        Output.BODY_VELOCITY,
        Output.WHEEL_VELOCITY,
    ):
        index = (
            Output.BODY_POSITION,
            Output.WHEEL_POSITION,
            Output.BODY_VELOCITY,
            Output.WHEEL_VELOCITY,
        ).index(out)
        C = zero_c.copy()
        C[index] = 1.0
        return C, zero_d
    if out in (Output.BODY_ACCELERATION, Output.WHEEL_ACCELERATION):
        ss = state_space(vehicle, damping_ns_per_m)
        row = 2 if out is Output.BODY_ACCELERATION else 3
        return ss.A[row].copy(), ss.B[row].copy()
    if out is Output.SUSPENSION_TRAVEL:
        return np.array([1.0, -1.0, 0.0, 0.0]), zero_d
    if out is Output.TYRE_DEFLECTION:
        return np.array([0.0, 1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    if out is Output.DYNAMIC_TYRE_LOAD:
        return (
            np.array([0.0, vehicle.k2, 0.0, vehicle.c2]),
            np.array([-vehicle.k2, -vehicle.c2, 0.0]),
        )
    # Output.DAMPER_VELOCITY
    return np.array([0.0, 0.0, -1.0, 1.0]), zero_d


# --------------------------------------------------------------------------- transfer functions


@dataclass(frozen=True)
class TransferFunction:
    """A rational transfer function in s, polynomials with the highest power first.

    Attributes:
        num: Numerator coefficients (numpy.polyval order).
        den: Denominator coefficients.
    """

    num: FloatArray
    den: FloatArray

    def __call__(self, s: npt.ArrayLike) -> ComplexArray:
        """Evaluate at complex frequencies s (rad/s)."""
        s_arr = np.asarray(s, dtype=np.complex128)
        return np.asarray(np.polyval(self.num, s_arr) / np.polyval(self.den, s_arr))

    def frequency_response(self, f_hz: npt.ArrayLike) -> ComplexArray:
        """Evaluate at s = j·2π·f for frequencies f (Hz)."""
        return self(2j * np.pi * np.asarray(f_hz, dtype=np.float64))


def characteristic_polynomial(
    vehicle: VehicleParams = DEFAULT_VEHICLE, damping_ns_per_m: float | None = None
) -> FloatArray:
    """D(s) = (m1·s² + c·s + k1)·(m2·s² + (c + c2)·s + k1 + k2) − (c·s + k1)², highest first."""
    c = _damping(vehicle, damping_ns_per_m)
    p1 = np.array([vehicle.m1, c, vehicle.k1])
    p2 = np.array([vehicle.m2, c + vehicle.c2, vehicle.k1 + vehicle.k2])
    q = np.array([c, vehicle.k1])
    return np.asarray(np.polysub(np.polymul(p1, p2), np.polymul(q, q)), dtype=np.float64)


def road_transfer_functions(
    vehicle: VehicleParams = DEFAULT_VEHICLE, damping_ns_per_m: float | None = None
) -> dict[str, TransferFunction]:
    """Road-to-body, road-to-wheel and road-to-travel transfer functions (general c2).

    With T(s) = c2·s + k2 and D(s) of :func:`characteristic_polynomial`:

        Y1/Y0 = (c·s + k1)·T / D,  Y2/Y0 = (m1·s² + c·s + k1)·T / D,  (Y1 − Y2)/Y0 = −m1·s²·T / D

    Returns:
        ``{"body": Y1/Y0, "wheel": Y2/Y0, "travel": (Y1 − Y2)/Y0}``.
    """
    c = _damping(vehicle, damping_ns_per_m)
    den = characteristic_polynomial(vehicle, c)
    tyre = np.array([vehicle.c2, vehicle.k2])
    body = np.polymul([c, vehicle.k1], tyre)
    wheel = np.polymul([vehicle.m1, c, vehicle.k1], tyre)
    travel = np.polymul([-vehicle.m1, 0.0, 0.0], tyre)
    return {
        "body": TransferFunction(_trim(body), den),
        "wheel": TransferFunction(_trim(wheel), den),
        "travel": TransferFunction(_trim(travel), den),
    }


def _trim(poly: npt.ArrayLike) -> FloatArray:
    """Drop leading zero coefficients (c2 = 0 lowers the degree), keeping at least one."""
    p = np.atleast_1d(np.asarray(poly, dtype=np.float64))
    nonzero = np.flatnonzero(p != 0.0)
    return p[nonzero[0] :] if nonzero.size else p[-1:]


# --------------------------------------------------------------------------- frequency response


def frequency_response(
    vehicle: VehicleParams,
    output: str | Output,
    omega_rad_s: npt.ArrayLike,
    source: str = "road",
    damping_ns_per_m: float | None = None,
) -> ComplexArray:
    """Complex frequency response of an output to the road elevation or the actuator force.

    For ``source="road"`` the input is the road elevation Y0 (its rate is s·Y0, so a tyre
    damping c2 is included); for ``source="force"`` it is F_act (N).

    Args:
        vehicle: Vehicle parameters.
        output: One of :class:`Output`.
        omega_rad_s: Angular frequencies ω (rad/s), any shape.
        source: ``"road"`` or ``"force"``.
        damping_ns_per_m: Mechanical suspension damping (N·s/m); the vehicle's c1 if None.

    Returns:
        H(jω) with the shape of ``omega_rad_s`` (output unit per m of road, or per N).

    Raises:
        ModelError: for an unknown output or source, or non-finite frequencies.
    """
    omega = np.asarray(omega_rad_s, dtype=np.float64)
    if not np.all(np.isfinite(omega)):
        raise ModelError("frequencies must be finite (rad/s)")
    if source not in ("road", "force"):
        raise ModelError(f"unknown input source {source!r}: allowed are road, force")
    ss = state_space(vehicle, damping_ns_per_m)
    C, D = output_matrices(vehicle, output, ss.damping_ns_per_m)
    s = 1j * omega.reshape(-1)
    if source == "road":
        b = ss.B[:, 0][None, :] + s[:, None] * ss.B[:, 1][None, :]
        d = D[0] + s * D[1]
    else:
        b = np.broadcast_to(ss.B[:, 2], (s.size, 4)).astype(np.complex128)
        d = np.full(s.size, D[2], dtype=np.complex128)
    m = s[:, None, None] * np.eye(4)[None, :, :] - ss.A[None, :, :]
    x = np.linalg.solve(m, b[:, :, None])[:, :, 0]
    h = x @ C + d
    return np.asarray(h.reshape(omega.shape), dtype=np.complex128)


@dataclass(frozen=True)
class BodeCurve:
    """Frequency response of one transfer function at frequencies f (Hz).

    Attributes:
        f_hz: Frequencies (Hz).
        response: Complex response H(j·2π·f).
    """

    f_hz: FloatArray
    response: ComplexArray

    @property
    def magnitude(self) -> FloatArray:
        """|H| (output unit per input unit)."""
        return np.asarray(np.abs(self.response), dtype=np.float64)

    @property
    def magnitude_db(self) -> FloatArray:
        """20·log10 |H| (dB)."""
        return np.asarray(20.0 * np.log10(np.abs(self.response)), dtype=np.float64)

    @property
    def phase_deg(self) -> FloatArray:
        """Unwrapped phase of H (degrees)."""
        return np.asarray(np.degrees(np.unwrap(np.angle(self.response))), dtype=np.float64)


def bode(
    vehicle: VehicleParams = DEFAULT_VEHICLE,
    f_hz: npt.ArrayLike | None = None,
    damping_ns_per_m: float | None = None,
) -> dict[str, BodeCurve]:
    """Bode data of the three road transfer functions (body, wheel, travel).

    Args:
        vehicle: Vehicle parameters.
        f_hz: Frequencies (Hz), all > 0; 0.1 to 100 Hz, 400 points log-spaced if None.
        damping_ns_per_m: Mechanical suspension damping (N·s/m); the vehicle's c1 if None.

    Raises:
        ModelError: if a frequency is not positive and finite.
    """
    f = np.logspace(-1.0, 2.0, 400) if f_hz is None else np.asarray(f_hz, dtype=np.float64)
    if not (np.all(np.isfinite(f)) and np.all(f > 0.0)):
        raise ModelError("Bode frequencies must be positive and finite (Hz)")
    omega = 2.0 * np.pi * f
    outputs = {
        "body": Output.BODY_POSITION,
        "wheel": Output.WHEEL_POSITION,
        "travel": Output.SUSPENSION_TRAVEL,
    }
    return {
        key: BodeCurve(f, frequency_response(vehicle, out, omega, "road", damping_ns_per_m))
        for key, out in outputs.items()
    }


# --------------------------------------------------------------------------- modes


@dataclass(frozen=True)
class VibrationMode:
    """One mode of vibration (a pair of eigenvalues of A).

    Attributes:
        natural_frequency_hz: Undamped natural frequency |λ|/(2π) (Hz).
        damped_frequency_hz: Damped natural frequency |Im λ|/(2π) (Hz); 0 if overdamped.
        damping_ratio: ζ = −Re λ / |λ| (for an overdamped pair, −(λa + λb)/(2·√(λa·λb))).
        eigenvalues: The pair of eigenvalues (1/s).
    """

    natural_frequency_hz: float
    damped_frequency_hz: float
    damping_ratio: float
    eigenvalues: tuple[complex, complex]


@dataclass(frozen=True)
class Modes:
    """The two modes of the quarter car.

    Attributes:
        body: The lower-frequency mode (body bounce).
        wheel: The higher-frequency mode (wheel hop).
    """

    body: VibrationMode
    wheel: VibrationMode


def modes(
    vehicle: VehicleParams = DEFAULT_VEHICLE, damping_ns_per_m: float | None = None
) -> Modes:
    """Natural frequencies and damping ratios from the eigenvalues of A.

    Complex-conjugate pairs are modes; real eigenvalues (overdamped) are paired in order of
    magnitude. The mode with the lower natural frequency is the body mode.
    """
    lam = np.linalg.eigvals(state_space(vehicle, damping_ns_per_m).A)
    tol = 1e-9 * float(np.max(np.abs(lam)))
    complex_upper = sorted((z for z in lam if z.imag > tol), key=abs)
    real = sorted((complex(z.real, 0.0) for z in lam if abs(z.imag) <= tol), key=abs)
    found: list[VibrationMode] = []
    for z in complex_upper:
        wn = float(abs(z))
        pair = (complex(z), complex(z.conjugate()))
        found.append(
            VibrationMode(
                wn / (2 * math.pi), abs(float(z.imag)) / (2 * math.pi), -float(z.real) / wn, pair
            )
        )
    for a, b in zip(real[0::2], real[1::2], strict=True):
        wn = math.sqrt(a.real * b.real)
        found.append(VibrationMode(wn / (2 * math.pi), 0.0, -(a.real + b.real) / (2 * wn), (a, b)))
    found.sort(key=lambda m: m.natural_frequency_hz)
    return Modes(body=found[0], wheel=found[1])
