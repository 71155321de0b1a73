"""Control laws of the three modes, designed on the quarter-car model.

**Active mode: LQR.** In the coordinates x = [y1 − y2, y2 − y0, ẏ1, ẏ2] the road enters
as its elevation rate ẏ0, white noise for the ISO 8608 waviness w = 2 (docs/model.md §1.8), so the
linear-quadratic regulator is the optimal stationary controller for

    J = E[ q_a·(ÿ1/a_ref)² + q_t·(F_t/F_static)² + q_s·((y1 − y2)/s_ref)² + q_u·(F_act/F_ref)² ]

(F_t = k2·(y2 − y0), the dynamic tyre load; ÿ1 contains F_act, hence a cross term). The
Riccati equation is solved with :func:`scipy.linalg.solve_continuous_are`. The car applies
gains on [y1, y2, ẏ1, ẏ2] only (:mod:`regen_graph.wire`): the road elevation, and
so the tyre deflection y2 − y0, is not available to the law. The LQR's tyre-deflection gain
is therefore dropped, and the three remaining gains are refined by minimising the same
cost J over them (exact, by the Lyapunov equation of the closed loop), starting from the
truncated LQR: with the comfort weights on the default car the truncated law costs 9.4 %
more than full-state LQR and the refined one 5.7 % (docs/model.md §7.5). Travel feedback
becomes g = [−k_s, +k_s, ...] on the absolute positions, which is a spring on the travel.

Weights by preference (:data:`COMFORT_WEIGHTS`, :data:`HANDLING_WEIGHTS`): comfort puts
the body acceleration first, handling the tyre load; both keep the suspension travel near
the passive car's.

**Skyhook** (:func:`skyhook_gains`) is offered beside the LQR: F = −c_sky·ẏ1 (+ an optional
groundhook −c_gnd·ẏ2).

**Regenerative mode**: the machine emulates a damper c_e in parallel with the mechanical
damper c_mech; the damping is chosen by preference (:func:`regen_damping`): the total
damping that minimises the ISO 2631-1 W_k-weighted body acceleration (comfort) or the
dynamic tyre load (handling) on the model, and for battery saving the damping that
harvests most (:func:`harvest_damping`: the mechanical damper's share against the coil's
loss). For w = 2 these optima depend on neither Φ0 nor the speed: the road rate is
white noise, whose intensity only scales every variance.

**Passive mode**: the machine open (no command force); only c_mech acts.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize

from harvest_controller.decision import Preference
from harvest_controller.plant import ClosedLoop, LinearLaw, PlantError, frequency_grid
from quarter_car_node.iso2631 import weighting_response
from quarter_car_node.vehicle import VehicleParams

FloatArray = npt.NDArray[np.float64]
Gains = tuple[float, float, float, float]


class LawDesignError(ValueError):
    """A control-law design that cannot be done (bad weights, unstable result)."""


@dataclass(frozen=True)
class LqrWeights:
    """Weights of the quadratic cost J (see the module docstring), all ≥ 0.

    Attributes:
        body_acceleration: q_a, on (ÿ1 / a_ref)².
        tyre_load: q_t, on (F_t / F_static)².
        travel: q_s, on ((y1 − y2) / s_ref)².
        force: q_u, on (F_act / F_ref)², > 0.
        acceleration_ref_mps2: a_ref (m/s²).
        travel_ref_m: s_ref (m).
        force_ref_n: F_ref (N).
    """

    body_acceleration: float
    tyre_load: float
    travel: float
    force: float
    acceleration_ref_mps2: float = 1.0
    travel_ref_m: float = 0.01
    force_ref_n: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("body_acceleration", "tyre_load", "travel"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise LawDesignError(f"LQR weight {name} must be finite and >= 0, got {value!r}")
        for name in ("force", "acceleration_ref_mps2", "travel_ref_m", "force_ref_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise LawDesignError(f"LQR weight {name} must be finite and > 0, got {value!r}")


COMFORT_WEIGHTS = LqrWeights(body_acceleration=1.0, tyre_load=0.3, travel=0.5, force=0.01)
"""Comfort first: body acceleration, with the tyre load and travel kept near the passive car's."""

HANDLING_WEIGHTS = LqrWeights(body_acceleration=0.2, tyre_load=10.0, travel=1.0, force=0.01)
"""Road holding first: the dynamic tyre load."""


def weights_for(preference: Preference) -> LqrWeights:
    """LQR weights of a preference (battery saving gets the comfort weights)."""
    return HANDLING_WEIGHTS if preference is Preference.HANDLING else COMFORT_WEIGHTS


# --------------------------------------------------------------------------- LQR


def _relative_plant(
    vehicle: VehicleParams, c: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(A, b_u, b_w, C_z, D_z) in x = [y1 − y2, y2 − y0, ẏ1, ẏ2], w = ẏ0, z = [ÿ1, F_t, y1 − y2].

    (the docstring of the module gives the cost these serve)
    """
    m1, m2, k1, k2, c2 = vehicle.m1, vehicle.m2, vehicle.k1, vehicle.k2, vehicle.c2
    A = np.array(
        [
            [0.0, 0.0, 1.0, -1.0],
            [0.0, 0.0, 0.0, 1.0],
            [-k1 / m1, 0.0, -c / m1, c / m1],
            [k1 / m2, -k2 / m2, c / m2, -(c + c2) / m2],
        ]
    )
    b_u = np.array([[0.0], [0.0], [1.0 / m1], [-1.0 / m2]])
    b_w = np.array([[0.0], [-1.0], [0.0], [c2 / m2]])
    C_z = np.vstack([A[2], [0.0, k2, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    D_z = np.array([[1.0 / m1], [0.0], [0.0]])
    return A, b_u, b_w, C_z, D_z


def _cost_matrices(
    vehicle: VehicleParams, c: float, weights: LqrWeights
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(Q, N, R) of J = x'Qx + 2x'Nu + u'Ru in the relative coordinates."""
    _, _, _, C_z, D_z = _relative_plant(vehicle, c)
    w = np.diag(
        [
            weights.body_acceleration / weights.acceleration_ref_mps2**2,
            weights.tyre_load / vehicle.static_tyre_load_n**2,
            weights.travel / weights.travel_ref_m**2,
        ]
    )
    Q = C_z.T @ w @ C_z
    N = C_z.T @ w @ D_z
    R = D_z.T @ w @ D_z + weights.force / weights.force_ref_n**2
    return Q, N, R


def quadratic_cost(
    vehicle: VehicleParams, c: float, weights: LqrWeights, K_rel: npt.ArrayLike
) -> float:
    """J per unit intensity of ẏ0 for u = −K_rel·x (relative coordinates); inf if unstable."""
    A, b_u, b_w, _, _ = _relative_plant(vehicle, c)
    Q, N, R = _cost_matrices(vehicle, c, weights)
    K = np.atleast_2d(np.asarray(K_rel, dtype=np.float64))
    A_c = A - b_u @ K
    if float(np.max(np.linalg.eigvals(A_c).real)) >= -1e-9:
        return math.inf
    Q_c = Q - N @ K - K.T @ N.T + K.T @ R @ K
    P = scipy.linalg.solve_continuous_lyapunov(A_c.T, -Q_c)
    return float((b_w.T @ P @ b_w).item())


def lqr_full_state(vehicle: VehicleParams, c: float, weights: LqrWeights) -> FloatArray:
    """Full-state LQR gain K_rel (u = −K_rel·x in [y1 − y2, y2 − y0, ẏ1, ẏ2])."""
    A, b_u, _, _, _ = _relative_plant(vehicle, c)
    Q, N, R = _cost_matrices(vehicle, c, weights)
    P = scipy.linalg.solve_continuous_are(A, b_u, Q, R, s=N)
    return np.asarray(np.linalg.solve(R, b_u.T @ P + N.T), dtype=np.float64).reshape(-1)


def relative_to_gains(K_rel: npt.ArrayLike) -> Gains:
    """Gains g on [y1, y2, ẏ1, ẏ2] of u = −K_rel·x when K_rel has no tyre-deflection term."""
    k = np.asarray(K_rel, dtype=np.float64).reshape(-1)
    if abs(k[1]) > 0.0:
        raise LawDesignError("the tyre deflection y2 − y0 is not available to the actuator law")
    return (-float(k[0]), float(k[0]), -float(k[2]), -float(k[3]))


@dataclass(frozen=True)
class LqrDesign:
    """An LQR design and what the implementable law loses against it.

    Attributes:
        gains: Implementable gains g on [y1, y2, ẏ1, ẏ2] (N/m, N·s/m).
        full_state_gain: Full-state K_rel on [y1 − y2, y2 − y0, ẏ1, ẏ2].
        cost_full: J of the full-state LQR.
        cost_truncated: J with the tyre-deflection gain dropped.
        cost: J of :attr:`gains` (after the refinement).
    """

    gains: Gains
    full_state_gain: tuple[float, float, float, float]
    cost_full: float
    cost_truncated: float
    cost: float


@functools.lru_cache(maxsize=64)
def design_lqr(
    vehicle: VehicleParams, mechanical_damping_ns_per_m: float, weights: LqrWeights
) -> LqrDesign:
    """LQR on the quarter car, reduced to the gains the actuator law can apply (cached).

    Args:
        vehicle: Vehicle parameters.
        mechanical_damping_ns_per_m: The mechanical damper in parallel (N·s/m).
        weights: Cost weights.

    Raises:
        LawDesignError: if no stabilising implementable law is found.
    """
    c = float(mechanical_damping_ns_per_m)
    K = lqr_full_state(vehicle, c, weights)
    cost_full = quadratic_cost(vehicle, c, weights, K)
    truncated = K.copy()
    truncated[1] = 0.0
    cost_truncated = quadratic_cost(vehicle, c, weights, truncated)
    scale = np.maximum(np.abs(truncated[[0, 2, 3]]), [1000.0, 100.0, 100.0])

    def objective(p: FloatArray) -> float:
        k = np.array([p[0], 0.0, p[1], p[2]]) * np.array([scale[0], 1.0, scale[1], scale[2]])
        value = quadratic_cost(vehicle, c, weights, k)
        return value if math.isfinite(value) else 1e30

    start = truncated[[0, 2, 3]] / scale
    if not math.isfinite(cost_truncated):
        start = np.zeros(3)  # the mechanical damper alone is stable when c > 0
    result = scipy.optimize.minimize(
        objective,
        start,
        method="Nelder-Mead",
        options={"xatol": 1e-6, "fatol": 1e-12 * max(cost_full, 1e-30), "maxiter": 4000},
    )
    best = np.array([result.x[0] * scale[0], 0.0, result.x[1] * scale[1], result.x[2] * scale[2]])
    cost = quadratic_cost(vehicle, c, weights, best)
    if math.isfinite(cost_truncated) and cost_truncated < cost:
        best, cost = truncated, cost_truncated
    if not math.isfinite(cost):
        raise LawDesignError(
            f"no stabilising LQR law with gains on [y1, y2, ẏ1, ẏ2] for weights {weights} "
            f"and mechanical damping {c} N·s/m"
        )
    return LqrDesign(
        relative_to_gains(best),
        (float(K[0]), float(K[1]), float(K[2]), float(K[3])),
        cost_full,
        cost_truncated,
        cost,
    )


def skyhook_gains(sky_damping_ns_per_m: float, ground_damping_ns_per_m: float = 0.0) -> Gains:
    """Skyhook (and groundhook) gains: F = −c_sky·ẏ1 − c_gnd·ẏ2.

    Raises:
        LawDesignError: for a negative damping.
    """
    for name, value in (("sky", sky_damping_ns_per_m), ("ground", ground_damping_ns_per_m)):
        if not (math.isfinite(value) and value >= 0.0):
            raise LawDesignError(f"{name} damping must be finite and >= 0 N·s/m, got {value!r}")
    return (0.0, 0.0, -float(sky_damping_ns_per_m), -float(ground_damping_ns_per_m))


# --------------------------------------------------------------------------- predictions


@dataclass(frozen=True)
class RideFigures:
    """Model predictions per road (Φ0, speed) for a linear law.

    Attributes:
        aw_rms_mps2: ISO 2631-1 W_k-weighted RMS body acceleration (m/s²).
        body_acc_rms_mps2: Unweighted RMS body acceleration (m/s²).
        tyre_load_rms_rel: RMS dynamic tyre load over the static load.
        travel_rms_m: RMS suspension travel (m).
        force_rms_n: RMS actuator force (N).
        damper_velocity_rms_mps: RMS damper velocity (m/s).
        actuator_power_w: Mean F_act·v_d (W): > 0 the machine absorbs.
    """

    aw_rms_mps2: float
    body_acc_rms_mps2: float
    tyre_load_rms_rel: float
    travel_rms_m: float
    force_rms_n: float
    damper_velocity_rms_mps: float
    actuator_power_w: float


def predict(
    vehicle: VehicleParams,
    mechanical_damping_ns_per_m: float,
    law: LinearLaw,
    phi0: float,
    speed_mps: float,
    band_rad_per_m: tuple[float, float] = (0.01, 100.0),
    points: int = 6000,
) -> RideFigures:
    """Stationary figures of a linear law on a road of Φ0 (m³/rad) at a speed (m/s), w = 2.

    ``points`` log-spaced frequencies over the road band carry the spectral integrals.

    Raises:
        PlantError: if the law makes the car unstable.
    """
    loop = ClosedLoop(vehicle, mechanical_damping_ns_per_m, law)
    omega = frequency_grid(speed_mps, band_rad_per_m, points=points)
    psd = phi0 * speed_mps / omega**2 * (omega <= speed_mps * band_rad_per_m[1])

    def var(h: npt.NDArray[np.complex128], weight: FloatArray | float = 1.0) -> float:
        return float(np.trapezoid(np.abs(h) ** 2 * psd * weight, omega))

    acc = loop.road_response("body_acceleration", omega)
    wk = np.abs(weighting_response(omega / (2.0 * math.pi))) ** 2
    force = loop.road_response("actuator_force", omega)
    v_d = loop.road_response("damper_velocity", omega)
    power = float(np.trapezoid(np.real(force * np.conj(v_d)) * psd, omega))
    return RideFigures(
        aw_rms_mps2=math.sqrt(var(acc, wk)),
        body_acc_rms_mps2=math.sqrt(var(acc)),
        tyre_load_rms_rel=math.sqrt(var(loop.road_response("dynamic_tyre_load", omega)))
        / vehicle.static_tyre_load_n,
        travel_rms_m=math.sqrt(var(loop.road_response("suspension_travel", omega))),
        force_rms_n=math.sqrt(var(force)),
        damper_velocity_rms_mps=math.sqrt(var(v_d)),
        actuator_power_w=power,
    )


# --------------------------------------------------------------------------- regen damping


@functools.lru_cache(maxsize=64)
def optimal_passive_damping(
    vehicle: VehicleParams,
    objective: str,
    bounds_ns_per_m: tuple[float, float],
) -> float:
    """The passive damping that is best for comfort or for handling (N·s/m).

    The total suspension damping that minimises ``"comfort"`` (W_k-weighted RMS body
    acceleration) or ``"handling"`` (RMS dynamic tyre load) on a w = 2 road, within
    bounds (cached).

    Raises:
        LawDesignError: for an unknown objective or bad bounds.
    """
    lo, hi = bounds_ns_per_m
    if not (0.0 < lo < hi and math.isfinite(hi)):
        raise LawDesignError(f"damping bounds must be 0 < low < high (N·s/m), got {(lo, hi)!r}")
    if objective not in ("comfort", "handling"):
        raise LawDesignError(f"unknown objective {objective!r}: allowed are comfort, handling")

    def cost(log_c: float) -> float:
        c = math.exp(log_c)
        fig = predict(vehicle, 0.0, LinearLaw(damping_ns_per_m=c), 1e-6, 10.0, points=2000)
        return fig.aw_rms_mps2 if objective == "comfort" else fig.tyre_load_rms_rel

    res = scipy.optimize.minimize_scalar(
        cost, bounds=(math.log(lo), math.log(hi)), method="bounded", options={"xatol": 1e-4}
    )
    return float(math.exp(res.x))


def regen_damping(
    preference: Preference,
    vehicle: VehicleParams,
    mechanical_damping_ns_per_m: float,
    max_damping_ns_per_m: float,
    harvest_optimum: Callable[[], float] | None = None,
    bounds_ns_per_m: tuple[float, float] | None = None,
) -> float:
    """The damping c_e (N·s/m) the machine emulates in regenerative mode, by preference.

    Args:
        preference: The user's preference.
        vehicle: Vehicle parameters (its c1 sets the default bounds 0.3·c1 to 3·c1 on the
            total damping).
        mechanical_damping_ns_per_m: The mechanical damper in parallel (N·s/m).
        max_damping_ns_per_m: The largest damping the machine can emulate (N·s/m).
        harvest_optimum: For battery saving, the damping that harvests most (from the
            power chain); ``max_damping_ns_per_m`` if None.
        bounds_ns_per_m: Bounds on the total damping for comfort and handling.

    Returns:
        c_e ≥ 0, at most ``max_damping_ns_per_m``.
    """
    c_mech = float(mechanical_damping_ns_per_m)
    if preference is Preference.BATTERY_SAVING:
        c_e = harvest_optimum() if harvest_optimum is not None else max_damping_ns_per_m
    else:
        bounds = bounds_ns_per_m or (0.3 * vehicle.c1, 3.0 * vehicle.c1)
        objective = "comfort" if preference is Preference.COMFORT else "handling"
        c_e = optimal_passive_damping(vehicle, objective, bounds) - c_mech
    return float(min(max(c_e, 0.0), max_damping_ns_per_m))


def harvest_damping(
    vehicle: VehicleParams,
    mechanical_damping_ns_per_m: float,
    max_damping_ns_per_m: float,
    short_circuit_damping_ns_per_m: float,
) -> float:
    """The emulated damping c_e (N·s/m) that puts most power into the battery.

    For w = 2 the power the road gives is the same for every linear suspension
    ((π/2)·k2·Φ0·v, docs/model.md §3.2), and the machine receives the share
    c_e/(c_mech + c_e) of it. Of that, the coil dissipates the share
    R_coil·i²/(F·v) = c_e/c_sc (c_sc = K²/R_coil, the short-circuit damping), so the power
    stored grows as

        h(c_e) = c_e/(c_mech + c_e) · (1 − c_e/c_sc),

    which is largest at c_e = √(c_mech² + c_sc·c_mech) − c_mech.

    Softer than the comfort optimum would only lose comfort and road holding too, so c_e
    is kept at or above it, and at most ``max_damping_ns_per_m``. (Rectifier and
    converter losses shift the optimum little: they fall with the current as the coil's do.)
    """
    c_m = float(mechanical_damping_ns_per_m)
    c_sc = float(short_circuit_damping_ns_per_m)
    best = math.sqrt(c_m * c_m + c_sc * c_m) - c_m
    floor = regen_damping(Preference.COMFORT, vehicle, c_m, max_damping_ns_per_m)
    return float(min(max(best, floor), max_damping_ns_per_m))


__all__ = [
    "COMFORT_WEIGHTS",
    "HANDLING_WEIGHTS",
    "LawDesignError",
    "LqrDesign",
    "LqrWeights",
    "PlantError",
    "RideFigures",
    "design_lqr",
    "harvest_damping",
    "lqr_full_state",
    "optimal_passive_damping",
    "predict",
    "quadratic_cost",
    "regen_damping",
    "relative_to_gains",
    "skyhook_gains",
    "weights_for",
]
