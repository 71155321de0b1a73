"""Switched model: every PWM period and every diode transition of the chain, resolved in time.

Circuit (docs/model.md §5.9): EMF e(t) with series resistance R_s and inductance L_s (the
machine coil; L_s may be 0 for an ideal source with internal resistance), a full-bridge
rectifier of four piecewise-linear diodes (V_f, R_on), the filter capacitor C_f, then
either the load straight across C_f or a boost stage (inductor L with R_L, switch with
R_sw, diode, output capacitor C_o) and the load across C_o. Loads: a resistor or a battery
(OCV in series with R_b).

The bridge conducts forward (one diagonal), backward (the other), blocks, or
*freewheels*: when the boost inductor pulls the filter capacitor below −2·V_f, all four
diodes conduct and carry the inductor's current from ground past the source, which then
only drives a circulating current through the two diode legs in parallel,
e = (R_s + R_on)·i_s (+ L_s·di_s/dt). A small filter capacitor in front of a large boost
inductance does this every half period of the source.

Method. Between transitions the circuit is linear time-invariant, ẋ = A_σ·x + B_σ·u with
u = (e, 1), for a topology σ = (bridge state, boost state): bridge conducting forward,
backward or blocking; switch on, diode conducting, or both off (DCM idle). Each step is
integrated *exactly* with the matrix exponential of the augmented system (first-order
hold on the EMF), so the stiffness of small time constants costs nothing and the
integrator is stable for any step. The PWM edges fall on the step grid; a diode
transition (a current reaching zero, a blocked diode becoming forward-biased) is found as
the sign change of a linear function of the state within a step, located by linear
interpolation and stepped to exactly. A current that reaches zero is set to zero.

Energies are integrated from the recorded states with the trapezoidal rule per interval
of constant topology, so the balance EMF energy = resistive and diode losses + load
energy + change of stored (inductor, capacitor) energy closes to the integration error.

:meth:`SwitchedSimulator.periodic_steady_state` finds the periodic steady state over a
common period of source and PWM by Newton shooting (a few periods instead of the
seconds a 1 mF, 1 kΩ output needs to settle).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from boost_converter_node.components import (
    BatteryParams,
    BoostParams,
    DiodeParams,
    ResistorLoad,
    is_battery,
)
from boost_converter_node.errors import (
    PowerChainError,
    require_duty,
    require_non_negative,
    require_positive,
)

Array = npt.NDArray[np.float64]
EmfFunction = Callable[[Array], Array]
DutyFunction = Callable[[float, Array], float]

# Bridge states (FREEWHEEL: all four diodes conduct, the bridge output below −2·V_f)
FORWARD, BLOCKED, BACKWARD, FREEWHEEL = 1, 0, -1, 2
# Boost states
NO_BOOST, SWITCH_ON, DIODE_ON, IDLE = -1, 0, 1, 2

MIN_STEPS_PER_PERIOD = 8
"""The switched model needs at least this many steps per PWM period."""

_EVENT_TOL = 1e-9


def _expm(a: Array) -> Array:
    """Matrix exponential by scaling and squaring of a degree-12 Taylor polynomial."""
    norm = float(np.abs(a).sum(axis=1).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    scaled = a / (2.0**squarings)
    eye = np.eye(a.shape[0])
    result = eye + scaled / 12.0
    for k in range(11, 0, -1):
        result = eye + (scaled @ result) / k
    for _ in range(squarings):
        result = result @ result
    return result


@dataclass(frozen=True)
class ChainCircuit:
    """The circuit the switched model integrates.

    Attributes:
        source_resistance_ohm: Series resistance of the source (machine coil) (Ω), > 0.
        source_inductance_h: Series inductance of the source (H), >= 0 (0: none).
        bridge_diode: Each of the four rectifier diodes.
        filter_capacitance_f: Filter capacitor across the bridge output (F).
        load: A battery or a resistor.
        boost: The boost stage, or None for the load straight across the filter capacitor.
    """

    source_resistance_ohm: float
    source_inductance_h: float
    bridge_diode: DiodeParams
    filter_capacitance_f: float
    load: BatteryParams | ResistorLoad
    boost: BoostParams | None = None

    def __post_init__(self) -> None:
        require_positive("source_resistance_ohm", self.source_resistance_ohm)
        require_non_negative("source_inductance_h", self.source_inductance_h)
        require_positive("filter_capacitance_f", self.filter_capacitance_f)
        if not isinstance(self.bridge_diode, DiodeParams):
            raise PowerChainError(f"bridge_diode must be a DiodeParams, got {self.bridge_diode!r}")
        is_battery(self.load)
        if self.boost is not None and not isinstance(self.boost, BoostParams):
            raise PowerChainError(f"boost must be a BoostParams or None, got {self.boost!r}")

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state variables, in order."""
        names: list[str] = []
        if self.source_inductance_h > 0.0:
            names.append("source_current_a")
        names.append("rectified_voltage_v")
        if self.boost is not None:
            names += ["inductor_current_a", "output_voltage_v"]
        return tuple(names)


@dataclass(frozen=True)
class SwitchedEnergy:
    """Energies of a switched run over its recorded window (J).

    Attributes:
        duration_s: Length of the window (s).
        source_j: Energy delivered by the EMF, ∫e·i dt.
        source_resistance_j: Loss in the source (coil) resistance.
        rectifier_j: Loss in the bridge diodes.
        inductor_j: Loss in the boost inductor's resistance.
        switch_j: Loss in the boost switch.
        diode_j: Loss in the boost diode.
        load_j: Energy into the load terminals (resistor, or battery terminals).
        battery_internal_j: Loss in the battery's internal resistance.
        battery_stored_j: Energy into the battery's OCV.
        stored_change_j: Change of the energy in inductors and capacitors.
    """

    duration_s: float
    source_j: float
    source_resistance_j: float
    rectifier_j: float
    inductor_j: float
    switch_j: float
    diode_j: float
    load_j: float
    battery_internal_j: float
    battery_stored_j: float
    stored_change_j: float

    @property
    def balance_error_j(self) -> float:
        """Source energy minus everything it went into (J); ~0 for a correct integration."""
        return self.source_j - (
            self.source_resistance_j
            + self.rectifier_j
            + self.inductor_j
            + self.switch_j
            + self.diode_j
            + self.load_j
            + self.stored_change_j
        )


@dataclass
class SwitchedRun:
    """Recorded waveforms of a switched run.

    Attributes:
        circuit: The circuit.
        time_s: Sample times (s), including every PWM edge and transition.
        states: State samples, shape (N, n_states), columns as ``circuit.state_names``.
        emf_v: EMF at the sample times (V).
        bridge: Bridge state of each interval (time_s[k], time_s[k+1]): FORWARD (+1),
            BLOCKED (0), BACKWARD (−1) or FREEWHEEL (2).
        boost_state: Boost state of each interval (SWITCH_ON, DIODE_ON, IDLE, or NO_BOOST).
        duty: Duty cycle of each PWM period started in the run.
    """

    circuit: ChainCircuit
    time_s: Array
    states: Array
    emf_v: Array
    bridge: npt.NDArray[np.int8]
    boost_state: npt.NDArray[np.int8]
    duty: list[float] = field(default_factory=list)

    @property
    def final_state(self) -> Array:
        """State at the end of the run."""
        return np.array(self.states[-1], dtype=np.float64)

    def state(self, name: str) -> Array:
        """One state variable's samples."""
        try:
            return self.states[:, self.circuit.state_names.index(name)]
        except ValueError:
            raise PowerChainError(
                f"no state {name!r}; the states are {', '.join(self.circuit.state_names)}"
            ) from None

    # ------------------------------------------------------------------ derived signals

    def _interval_source_current(self) -> tuple[Array, Array]:
        """Signed source current at the start and end of each interval."""
        c = self.circuit
        if c.source_inductance_h > 0.0:
            i = self.state("source_current_a")
            return i[:-1], i[1:]
        fw = self.bridge == FREEWHEEL
        s = np.where(fw, 0.0, self.bridge.astype(np.float64))
        v = self.state("rectified_voltage_v")
        r_d = c.bridge_diode.on_resistance_ohm
        r = c.source_resistance_ohm + 2.0 * r_d
        r_circ = c.source_resistance_ohm + r_d
        drop = 2.0 * c.bridge_diode.forward_voltage_v
        e = self.emf_v
        a = np.where(fw, e[:-1] / r_circ, (e[:-1] - s * (v[:-1] + drop)) / r * np.abs(s))
        b = np.where(fw, e[1:] / r_circ, (e[1:] - s * (v[1:] + drop)) / r * np.abs(s))
        return a, b

    def _interval_bridge_current(self, i0: Array, i1: Array) -> tuple[Array, Array]:
        """Bridge output current (into the filter node) at the start and end of each interval.

        Args:
            i0: Source current at the interval starts.
            i1: Source current at the interval ends.
        """
        c = self.circuit
        fw = self.bridge == FREEWHEEL
        if not np.any(fw):
            return np.abs(i0), np.abs(i1)
        v = self.state("rectified_voltage_v")
        r_d = c.bridge_diode.on_resistance_ohm
        drop = 2.0 * c.bridge_diode.forward_voltage_v
        a = np.where(fw, (-v[:-1] - drop) / r_d, np.abs(i0))
        b = np.where(fw, (-v[1:] - drop) / r_d, np.abs(i1))
        return a, b

    def source_current_a(self) -> Array:
        """Signed source current at the sample times (A); at a transition, the later value."""
        a, b = self._interval_source_current()
        return np.concatenate([a, b[-1:]])

    def _load_voltage(self) -> Array:
        if self.circuit.boost is not None:
            return self.state("output_voltage_v")
        return self.state("rectified_voltage_v")

    def load_current_a(self) -> Array:
        """Current into the load (A)."""
        v = self._load_voltage()
        load = self.circuit.load
        if isinstance(load, BatteryParams):
            return (v - load.open_circuit_voltage_v) / load.internal_resistance_ohm
        return v / load.resistance_ohm

    def mean(self, signal: Array) -> float:
        """Time average of a signal sampled at ``time_s`` (trapezoidal)."""
        t = self.time_s
        return float(np.sum(0.5 * (signal[1:] + signal[:-1]) * np.diff(t)) / (t[-1] - t[0]))

    def energies(self) -> SwitchedEnergy:
        """Energy flows over the recorded window."""
        c = self.circuit
        dt = np.diff(self.time_s)

        def integral(p0: Array, p1: Array) -> float:
            return float(np.sum(0.5 * (p0 + p1) * dt))

        i0, i1 = self._interval_source_current()
        e = self.emf_v
        diode = c.bridge_diode
        source = integral(e[:-1] * i0, e[1:] * i1)
        r_s = integral(c.source_resistance_ohm * i0**2, c.source_resistance_ohm * i1**2)
        # Four diodes: 2·V_f·i_b + R_on·(i_b² + i_s²) (= 2·V_f·|i| + 2·R_on·i² on a diagonal).
        b0, b1 = self._interval_bridge_current(i0, i1)
        vf, rd = diode.forward_voltage_v, diode.on_resistance_ohm
        rect = integral(2.0 * vf * b0 + rd * (b0**2 + i0**2), 2.0 * vf * b1 + rd * (b1**2 + i1**2))
        ind = sw = dio = 0.0
        stored = 0.5 * c.filter_capacitance_f * self.state("rectified_voltage_v") ** 2
        if c.source_inductance_h > 0.0:
            stored = stored + 0.5 * c.source_inductance_h * self.state("source_current_a") ** 2
        if c.boost is not None:
            b = c.boost
            il = self.state("inductor_current_a")
            on = (self.boost_state == SWITCH_ON).astype(np.float64)
            dd = (self.boost_state == DIODE_ON).astype(np.float64)
            ind = integral(
                b.inductor_resistance_ohm * il[:-1] ** 2, b.inductor_resistance_ohm * il[1:] ** 2
            )
            sw = integral(
                on * b.switch_resistance_ohm * il[:-1] ** 2,
                on * b.switch_resistance_ohm * il[1:] ** 2,
            )
            vd, rd = b.diode.forward_voltage_v, b.diode.on_resistance_ohm
            dio = integral(
                dd * (vd * il[:-1] + rd * il[:-1] ** 2), dd * (vd * il[1:] + rd * il[1:] ** 2)
            )
            stored = (
                stored
                + 0.5 * b.inductance_h * il**2
                + 0.5 * b.output_capacitance_f * self.state("output_voltage_v") ** 2
            )
        v = self._load_voltage()
        il_load = self.load_current_a()
        load_p = v * il_load
        load = integral(load_p[:-1], load_p[1:])
        internal = stored_b = 0.0
        if isinstance(c.load, BatteryParams):
            rb, voc = c.load.internal_resistance_ohm, c.load.open_circuit_voltage_v
            internal = integral(rb * il_load[:-1] ** 2, rb * il_load[1:] ** 2)
            stored_b = integral(voc * il_load[:-1], voc * il_load[1:])
        return SwitchedEnergy(
            duration_s=float(self.time_s[-1] - self.time_s[0]),
            source_j=source,
            source_resistance_j=r_s,
            rectifier_j=rect,
            inductor_j=ind,
            switch_j=sw,
            diode_j=dio,
            load_j=load,
            battery_internal_j=internal,
            battery_stored_j=stored_b,
            stored_change_j=float(stored[-1] - stored[0]),
        )


@dataclass(frozen=True)
class _Topology:
    """Linear system and validity constraints of one topology."""

    a: Array
    b: Array  # columns: e, 1
    gx: Array  # constraint rows (g >= 0 valid): g = gx·x + ge·e + g1
    ge: Array
    g1: Array
    transitions: tuple[tuple[int, int, int | None], ...]  # (bridge, boost, state to zero)


class SwitchedSimulator:
    """Integrates a :class:`ChainCircuit` through every PWM period and diode transition.

    Args:
        circuit: The circuit.
        emf: EMF as a vectorised function of time, e(t_s) (V).
        duty: Duty cycle in [0, 1), or a function (t_s, state) -> duty called at the start
            of every PWM period (a modulator with feedback). Ignored without a boost stage.
        steps_per_period: Integration steps per PWM period (>= 8).
        step_s: Step without a boost stage (s); default 1/2000 of a second's hundredth.
    """

    def __init__(
        self,
        circuit: ChainCircuit,
        emf: EmfFunction,
        duty: float | DutyFunction = 0.0,
        steps_per_period: int = 100,
        step_s: float | None = None,
    ) -> None:
        self.circuit = circuit
        self.emf = emf
        if not callable(duty):
            require_duty("duty", duty)
        self.duty = duty
        if int(steps_per_period) < MIN_STEPS_PER_PERIOD:
            raise PowerChainError(
                f"steps_per_period must be >= {MIN_STEPS_PER_PERIOD}, got {steps_per_period!r}"
            )
        self.steps_per_period = int(steps_per_period)
        if circuit.boost is not None:
            self.step_s = circuit.boost.period_s / self.steps_per_period
            if step_s is not None and step_s < self.step_s:
                self.step_s = require_positive("step_s", step_s)
        else:
            self.step_s = require_positive("step_s", 5e-6 if step_s is None else step_s)
        self._names = circuit.state_names
        self._n = len(self._names)
        self._topologies: dict[tuple[int, int], _Topology] = {}
        self._cache: dict[tuple[int, int, float], Array] = {}
        self._has_l = circuit.source_inductance_h > 0.0
        self._i_s = 0 if self._has_l else -1
        self._v_r = 1 if self._has_l else 0
        self._i_l = self._v_r + 1 if circuit.boost is not None else -1
        self._v_o = self._v_r + 2 if circuit.boost is not None else -1

    # ------------------------------------------------------------------ topologies

    def _topology(self, bridge: int, boost: int) -> _Topology:
        key = (bridge, boost)
        topo = self._topologies.get(key)
        if topo is None:
            topo = self._build(bridge, boost)
            self._topologies[key] = topo
        return topo

    def _build(self, s: int, bst: int) -> _Topology:
        c = self.circuit
        n = self._n
        a = np.zeros((n, n))
        b = np.zeros((n, 2))
        rows: list[tuple[Array, float, float, tuple[int, int, int | None]]] = []
        drop = 2.0 * c.bridge_diode.forward_voltage_v
        r_d = c.bridge_diode.on_resistance_ohm
        r_src = c.source_resistance_ohm + 2.0 * r_d
        r_circ = c.source_resistance_ohm + r_d  # the source across two parallel diode legs
        cf = c.filter_capacitance_f
        vr, i_s = self._v_r, self._i_s

        def unit(k: int, sign: float = 1.0) -> Array:
            v = np.zeros(n)
            v[k] = sign
            return v

        if s == FREEWHEEL:
            # Bridge output current (−v_r − 2·V_f)/R_on into the filter node; the source
            # current circulates; a diagonal stops when |i_s| reaches the output current.
            a[vr, vr] += -1.0 / (r_d * cf)
            b[vr, 1] += -drop / (r_d * cf)
            if self._has_l:
                ls = c.source_inductance_h
                a[i_s, i_s] = -r_circ / ls
                b[i_s, 0] = 1.0 / ls
                for sign, after in ((-1.0, FORWARD), (1.0, BACKWARD)):
                    g = unit(vr, -1.0 / r_d)
                    g[i_s] = sign
                    rows.append((g, 0.0, -drop / r_d, (after, bst, None)))
            else:
                for sign, after in ((-1.0, FORWARD), (1.0, BACKWARD)):
                    rows.append(
                        (unit(vr, -1.0 / r_d), sign / r_circ, -drop / r_d, (after, bst, None))
                    )
        elif self._has_l:
            ls = c.source_inductance_h
            if s != BLOCKED:
                a[i_s, i_s] = -r_src / ls
                a[i_s, vr] = -s / ls
                b[i_s, 0] = 1.0 / ls
                b[i_s, 1] = -s * drop / ls
                a[vr, i_s] += s / cf
                rows.append((unit(i_s, float(s)), 0.0, 0.0, (BLOCKED, bst, i_s)))
                # The other two diodes turn on when v_r + 2·V_f + R_on·|i_s| falls below 0.
                g = unit(vr, 1.0)
                g[i_s] = s * r_d
                rows.append((g, 0.0, drop, (FREEWHEEL, bst, None)))
        elif s != BLOCKED:
            a[vr, vr] += -1.0 / (r_src * cf)
            b[vr, 0] += s / (r_src * cf)
            b[vr, 1] += -drop / (r_src * cf)
            rows.append((unit(vr, -1.0), float(s), -drop, (BLOCKED, bst, None)))
            # v_r + 2·V_f + R_on·i_b >= 0 with i_b = (s·e − v_r − 2·V_f)/r_src.
            k = r_d / r_src
            rows.append((unit(vr, 1.0 - k), s * k, drop * (1.0 - k), (FREEWHEEL, bst, None)))
        if s == BLOCKED:
            # Blocked while |e| <= v_r + 2·V_f: both turn-on conditions as constraints.
            rows.append((unit(vr, 1.0), -1.0, drop, (FORWARD, bst, None)))
            rows.append((unit(vr, 1.0), 1.0, drop, (BACKWARD, bst, None)))

        def load_terms(k: int, cap: float) -> None:
            load = c.load
            if isinstance(load, BatteryParams):
                a[k, k] += -1.0 / (load.internal_resistance_ohm * cap)
                b[k, 1] += load.open_circuit_voltage_v / (load.internal_resistance_ohm * cap)
            else:
                a[k, k] += -1.0 / (load.resistance_ohm * cap)

        if c.boost is None:
            load_terms(vr, cf)
        else:
            bp = c.boost
            il, vo = self._i_l, self._v_o
            ind = bp.inductance_h
            a[vr, il] += -1.0 / cf
            if bst == SWITCH_ON:
                a[il, vr] = 1.0 / ind
                a[il, il] = -bp.on_path_resistance_ohm / ind
            elif bst == DIODE_ON:
                a[il, vr] = 1.0 / ind
                a[il, il] = -bp.off_path_resistance_ohm / ind
                a[il, vo] = -1.0 / ind
                b[il, 1] = -bp.diode.forward_voltage_v / ind
                a[vo, il] += 1.0 / bp.output_capacitance_f
                rows.append((unit(il, 1.0), 0.0, 0.0, (s, IDLE, il)))
            else:  # IDLE: diode turns on when v_r > v_o + V_D
                g = np.zeros(n)
                g[vo] = 1.0
                g[vr] = -1.0
                rows.append((g, 0.0, bp.diode.forward_voltage_v, (s, DIODE_ON, None)))
            load_terms(vo, bp.output_capacitance_f)
        if rows:
            gx = np.array([r[0] for r in rows])
            ge = np.array([r[1] for r in rows])
            g1 = np.array([r[2] for r in rows])
        else:
            gx = np.zeros((0, n))
            ge = np.zeros(0)
            g1 = np.zeros(0)
        return _Topology(a, b, gx, ge, g1, tuple(r[3] for r in rows))

    def _discretise(self, topo: _Topology, h: float) -> Array:
        """Matrix W with [x(h); g(h)] = W·[x; e0; 1; e1 − e0] (first-order hold on e)."""
        n = self._n
        f = np.zeros((n + 3, n + 3))
        f[:n, :n] = topo.a * h
        f[:n, n : n + 2] = topo.b * h
        f[n, n + 2] = 1.0  # e grows by (e1 − e0) over the step (time scaled to 1)
        m = _expm(f)[:n, :]
        k = topo.gx.shape[0]
        w = np.zeros((n + k, n + 3))
        w[:n] = m
        if k:
            w[n:] = topo.gx @ m
            w[n:, n] += topo.ge
            w[n:, n + 1] += topo.g1
            w[n:, n + 2] += topo.ge
        return w

    def _w(self, bridge: int, boost: int, h: float) -> Array:
        key = (bridge, boost, h)
        w = self._cache.get(key)
        if w is None:
            w = self._discretise(self._topology(bridge, boost), h)
            if len(self._cache) > 4096:
                self._cache.clear()
            self._cache[key] = w
        return w

    # ------------------------------------------------------------------ classification

    def _classify_bridge(self, x: Array, e: float) -> tuple[int, Array]:
        c = self.circuit
        drop = 2.0 * c.bridge_diode.forward_voltage_v
        r_d = c.bridge_diode.on_resistance_ohm
        v = x[self._v_r]
        if self._has_l:
            i = x[self._i_s]
            if -v - drop - r_d * abs(i) > 0.0:
                return FREEWHEEL, x
            if i > _EVENT_TOL:
                return FORWARD, x
            if i < -_EVENT_TOL:
                return BACKWARD, x
            x = x.copy()
            x[self._i_s] = 0.0
        elif (-v - drop) / r_d > abs(e) / (c.source_resistance_ohm + r_d):
            return FREEWHEEL, x
        if e - v - drop > 0.0:
            return FORWARD, x
        if -e - v - drop > 0.0:
            return BACKWARD, x
        return BLOCKED, x

    def _classify_off(self, x: Array) -> tuple[int, Array]:
        bp = self.circuit.boost
        assert bp is not None
        if x[self._i_l] > _EVENT_TOL:
            return DIODE_ON, x
        x = x.copy()
        x[self._i_l] = 0.0
        if x[self._v_r] - x[self._v_o] - bp.diode.forward_voltage_v > 0.0:
            return DIODE_ON, x
        return IDLE, x

    # ------------------------------------------------------------------ stepping

    def _step(
        self,
        x: Array,
        bridge: int,
        boost: int,
        t0: float,
        h: float,
        e0: float,
        e1: float,
        rec: _Recorder | None,
    ) -> tuple[Array, int, int]:
        """One grid step with event location; returns the end state and topology."""
        n = self._n
        t = t0
        e_start = e0
        remaining = h
        full = True
        for _ in range(16):
            w = (
                self._w(bridge, boost, h)
                if full
                else self._discretise(self._topology(bridge, boost), remaining)
            )
            z = np.empty(n + 3)
            z[:n] = x
            z[n] = e_start
            z[n + 1] = 1.0
            z[n + 2] = e1 - e_start
            r = w @ z
            g = r[n:]
            if g.size == 0 or g.min() >= -_EVENT_TOL:
                x_end = r[:n]
                if rec is not None:
                    rec.add(t0 + h, x_end, e1, bridge, boost)
                return x_end, bridge, boost
            topo = self._topology(bridge, boost)
            g_start = topo.gx @ x + topo.ge * e_start + topo.g1
            viol = np.flatnonzero(g < -_EVENT_TOL)
            theta = np.clip(g_start[viol] / (g_start[viol] - g[viol]), 0.0, 1.0)
            j = int(viol[np.argmin(theta)])
            th = float(theta.min())
            tau = th * remaining
            e_tau = e_start + th * (e1 - e_start)
            if tau > 0.0:
                wt = self._discretise(topo, tau)
                z[n + 2] = e_tau - e_start
                x = (wt @ z)[:n]
                if rec is not None:
                    rec.add(t + tau, x, e_tau, bridge, boost)
            nb, nbo, zero = topo.transitions[j]
            if zero is not None:
                x = x.copy()
                x[zero] = 0.0
            bridge, boost = nb, nbo
            t += tau
            e_start = e_tau
            remaining -= tau
            full = False
            if remaining <= 1e-15 * h:
                return x, bridge, boost
        # Too many transitions in one step (chattering at a threshold): take the rest as is.
        wt = self._discretise(self._topology(bridge, boost), remaining)
        z = np.empty(n + 3)
        z[:n] = x
        z[n] = e_start
        z[n + 1] = 1.0
        z[n + 2] = e1 - e_start
        x = (wt @ z)[:n]
        if rec is not None:
            rec.add(t0 + h, x, e1, bridge, boost)
        return x, bridge, boost

    def _segment(
        self,
        x: Array,
        bridge: int,
        boost: int,
        t_a: float,
        t_b: float,
        steps: int,
        rec: _Recorder | None,
    ) -> tuple[Array, int, int]:
        h = (t_b - t_a) / steps
        times: Array = t_a + h * np.arange(steps + 1, dtype=np.float64)
        e = np.asarray(self.emf(times), dtype=np.float64)
        if e.shape != times.shape:
            e = np.broadcast_to(e, times.shape).astype(np.float64)
        el = e.tolist()
        for k in range(steps):
            x, bridge, boost = self._step(x, bridge, boost, times[k], h, el[k], el[k + 1], rec)
        return x, bridge, boost

    def initial_state(self) -> Array:
        """Default start: everything discharged, a battery's capacitor at its OCV."""
        x = np.zeros(self._n)
        load = self.circuit.load
        if isinstance(load, BatteryParams):
            k = self._v_o if self.circuit.boost is not None else self._v_r
            x[k] = load.open_circuit_voltage_v
        return x

    def run(
        self,
        duration_s: float,
        x0: npt.ArrayLike | None = None,
        t0_s: float = 0.0,
        record: bool = True,
        record_substeps: int = 1,
    ) -> SwitchedRun:
        """Integrate for duration_s (whole PWM periods with a boost stage).

        Args:
            duration_s: Length of the run (s), rounded to whole PWM periods with a boost.
            x0: Start state (default :meth:`initial_state`).
            t0_s: Start time (s).
            record: Keep every sample (False keeps only the start and end).
            record_substeps: When recording, split every step into this many (the PWM
                edges stay where they are): the states are exact at any step, but the
                energies are integrated by the trapezoidal rule between the samples, which
                needs samples closer than the circuit's fastest time constant.

        Returns:
            The run.
        """
        require_positive("duration_s", duration_s)
        x = self.initial_state() if x0 is None else np.array(x0, dtype=np.float64)
        if x.shape != (self._n,):
            raise PowerChainError(
                f"x0 must have {self._n} values ({', '.join(self._names)}), got {x.shape}"
            )
        e0 = float(np.asarray(self.emf(np.array([t0_s])), dtype=np.float64).reshape(-1)[0])
        rec = _Recorder(self._n)
        rec.add(t0_s, x, e0, 0, 0)
        inner = rec if record else None
        sub = int(record_substeps) if record else 1
        if sub < 1:
            raise PowerChainError(f"record_substeps must be >= 1, got {record_substeps!r}")
        bridge, x = self._classify_bridge(x, e0)
        duties: list[float] = []
        c = self.circuit
        if c.boost is not None:
            period = c.boost.period_s
            n_periods = max(1, round(duration_s / period))
            n = self.steps_per_period
            t = t0_s
            for k in range(n_periods):
                t = t0_s + k * period
                d = self.duty(t, x.copy()) if callable(self.duty) else self.duty
                d = require_duty("duty", d)
                duties.append(d)
                n_on = round(d * n)
                if d > 0.0:
                    n_on = max(1, min(n - 1, n_on))
                    x, bridge, _ = self._segment(
                        x, bridge, SWITCH_ON, t, t + d * period, n_on * sub, inner
                    )
                boost, x = self._classify_off(x)
                x, bridge, _ = self._segment(
                    x, bridge, boost, t + d * period, t + period, (n - n_on) * sub, inner
                )
            t_end = t0_s + n_periods * period
        else:
            n_steps = max(1, math.ceil(duration_s / self.step_s - 1e-9)) * sub
            chunk = 2000
            done = 0
            h = duration_s / n_steps
            while done < n_steps:
                k = min(chunk, n_steps - done)
                ta = t0_s + done * h
                x, bridge, _ = self._segment(x, bridge, NO_BOOST, ta, ta + k * h, k, inner)
                done += k
            t_end = t0_s + duration_s
        if not record:
            e_end = float(np.asarray(self.emf(np.array([t_end])), dtype=np.float64).reshape(-1)[0])
            rec.add(t_end, x, e_end, bridge, NO_BOOST)
        return rec.result(self.circuit, duties)

    def periodic_steady_state(
        self,
        period_s: float,
        x0: npt.ArrayLike | None = None,
        warmup_periods: int = 3,
        record_periods: int = 1,
        tol: float = 1e-9,
        max_iterations: int = 12,
        record_substeps: int = 1,
    ) -> SwitchedRun:
        """Find the periodic steady state by Newton shooting, then record it.

        The EMF and the duty cycle must repeat with period_s (a common multiple of the
        source and PWM periods; one PWM period for a constant EMF).

        Args:
            period_s: The common period (s).
            x0: Start of the search (default :meth:`initial_state`).
            warmup_periods: Periods integrated before the Newton iteration.
            record_periods: Periods recorded in the steady state.
            tol: Relative tolerance on x(T) − x(0).
            max_iterations: Newton iterations before falling back to plain integration.
            record_substeps: Sub-steps of every step in the recorded run (:meth:`run`).

        Returns:
            The recorded steady-state run.

        Raises:
            PowerChainError: If no periodic state is found.
        """
        require_positive("period_s", period_s)
        x = self.initial_state() if x0 is None else np.array(x0, dtype=np.float64)
        if warmup_periods > 0:
            x = self.run(warmup_periods * period_s, x, record=False).final_state
        n = self._n

        def period_map(xs: Array) -> Array:
            return self.run(period_s, xs, record=False).final_state

        converged = False
        for _ in range(max_iterations):
            fx = period_map(x)
            r = fx - x
            scale = 1.0 + np.abs(x)
            if np.all(np.abs(r) <= tol * scale):
                converged = True
                break
            jac = np.empty((n, n))
            for j in range(n):
                xp = x.copy()
                delta = 1e-6 * scale[j]
                xp[j] += delta
                jac[:, j] = (period_map(xp) - fx) / delta
            try:
                dx = np.linalg.solve(jac - np.eye(n), -r)
            except np.linalg.LinAlgError:
                break
            x = x + dx
        if not converged:
            # Fall back to integrating until the state repeats.
            for _ in range(2000):
                fx = period_map(x)
                if np.all(np.abs(fx - x) <= 1e3 * tol * (1.0 + np.abs(x))):
                    converged = True
                    x = fx
                    break
                x = fx
        if not converged:
            raise PowerChainError(
                f"no periodic steady state found for period_s={period_s:g}: the circuit does "
                "not settle to a state that repeats every period"
            )
        return self.run(record_periods * period_s, x, record=True, record_substeps=record_substeps)


class _Recorder:
    """Collects samples and the topology of the interval that ends at each one."""

    def __init__(self, n: int) -> None:
        self.t: list[float] = []
        self.x: list[Array] = []
        self.e: list[float] = []
        self.bridge: list[int] = []
        self.boost: list[int] = []

    def add(self, t: float, x: Array, e: float, bridge: int, boost: int) -> None:
        self.t.append(t)
        self.x.append(x)
        self.e.append(e)
        self.bridge.append(bridge)
        self.boost.append(boost)

    def result(self, circuit: ChainCircuit, duties: list[float]) -> SwitchedRun:
        return SwitchedRun(
            circuit=circuit,
            time_s=np.array(self.t),
            states=np.array(self.x),
            emf_v=np.array(self.e),
            bridge=np.array(self.bridge[1:], dtype=np.int8),
            boost_state=np.array(self.boost[1:], dtype=np.int8),
            duty=duties,
        )


def sine_emf(amplitude_v: float, frequency_hz: float, phase_rad: float = 0.0) -> EmfFunction:
    """A sinusoidal EMF e(t) = A·sin(2π·f·t + φ)."""
    w = 2.0 * math.pi * require_positive("frequency_hz", frequency_hz)
    amp = require_non_negative("amplitude_v", amplitude_v)

    def emf(t: Array) -> Array:
        return amp * np.sin(w * t + phase_rad)

    return emf


def constant_emf(value_v: float) -> EmfFunction:
    """A constant EMF (a constant damper velocity)."""
    v = float(value_v)

    def emf(t: Array) -> Array:
        return np.full(np.shape(t), v)

    return emf


def sampled_emf(time_s: npt.ArrayLike, emf_v: npt.ArrayLike) -> EmfFunction:
    """EMF interpolated linearly between samples (held at the ends)."""
    t = np.asarray(time_s, dtype=np.float64)
    e = np.asarray(emf_v, dtype=np.float64)
    if t.shape != e.shape or t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0.0):
        raise PowerChainError("sampled EMF needs increasing times and values of the same length")

    def emf(tt: Array) -> Array:
        return np.interp(tt, t, e)

    return emf
