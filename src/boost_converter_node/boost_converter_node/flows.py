"""Power flows of the chain sample by sample (the averaged model at the physics rate).

Each physics sample carries the damper velocity v_d and the force F the car applied; the
machine current is i = F/K (the converter's current loop makes it so) and the mechanical
power F·v_d = e·i enters the machine. The flows below split it, per sample and vectorised,
along one of three paths:

* **passive boost** (regenerative, converter on): the bridge diodes rectify, the filter
  capacitor sits at V_in = K·|v| − (R_coil + 2·R_on)·|i| − 2·V_f, and the boost stage runs
  at the duty cycle that makes its input draw |i| (:func:`~boost_converter_node.averaged.
  duty_for_input_current`, exact periodic steady state in CCM or DCM). Possible while
  V_in > 0, D <= D_max, and the current is not above what the boost passes at D = 0;
* **passive direct** (regenerative, converter off): the bridge straight on the battery;
  the current is what the circuit gives, max(K·|v| − 2·V_f − OCV, 0)/(R_coil + 2·R_on + R_b)
  (the dead zone);
* **synchronous** (active mode, and any sample the passive hardware cannot realise): the
  bridge's MOSFETs conduct as an H-bridge (2·R_sw in the path) and the converter runs
  bidirectionally between the DC link and the battery (conduction losses R_L and R_sw on
  the battery current); power may flow either way.

On every path the battery current follows from the power that reaches the battery,
(OCV + R_b·I)·I = P, so the split closes: F·v = coil + rectifier + switch + converter +
battery internal + stored (+ what a battery at its power limit could not give).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from boost_converter_node.averaged import boost_at_input_current
from boost_converter_node.components import BatteryParams
from boost_converter_node.params import PowerChainParams

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class SampleFlows:
    """Per-sample power flows (arrays of the block's length; W unless stated).

    Attributes:
        duty: Duty cycle of the boost stage.
        machine_current_a: |i| (A).
        rectified_voltage_v: Filter capacitor (DC link) voltage (V).
        mechanical_power_w: F·v_d, > 0 absorbed from the motion.
        coil_loss_w: R_coil·i².
        rectifier_loss_w: Bridge loss (diodes, or MOSFETs when synchronous).
        switch_loss_w: Converter switch loss.
        converter_loss_w: Converter inductor and diode loss.
        battery_internal_loss_w: R_b·I_b².
        harvested_power_w: OCV·I_b, into the battery's EMF (< 0 when driving).
        battery_current_a: I_b (A, > 0 charging).
        unmet_power_w: Power a battery at its power limit could not give (<= 0).
        synchronous: Sample on the synchronous (H-bridge) path.
        feasible: Sample realisable by the path it is on (see the path functions).
    """

    duty: Array
    machine_current_a: Array
    rectified_voltage_v: Array
    mechanical_power_w: Array
    coil_loss_w: Array
    rectifier_loss_w: Array
    switch_loss_w: Array
    converter_loss_w: Array
    battery_internal_loss_w: Array
    harvested_power_w: Array
    battery_current_a: Array
    unmet_power_w: Array
    synchronous: BoolArray
    feasible: BoolArray

    @property
    def balance_error_w(self) -> Array:
        """F·v minus everything it went into (W); zero up to rounding."""
        return self.mechanical_power_w - (
            self.coil_loss_w
            + self.rectifier_loss_w
            + self.switch_loss_w
            + self.converter_loss_w
            + self.battery_internal_loss_w
            + self.harvested_power_w
            + self.unmet_power_w
        )


def _battery_side(
    power_w: Array, battery: BatteryParams, extra_resistance_ohm: float = 0.0
) -> tuple[Array, Array, Array]:
    """Battery current, extra-resistance loss and unmet power for power P towards the OCV.

    Solves (OCV + (R_b + R_x)·I)·I = P; beyond the battery's power limit the current is
    its max-power current and the shortfall is returned as unmet power (<= 0).
    """
    v = battery.open_circuit_voltage_v
    r = battery.internal_resistance_ohm + extra_resistance_ohm
    disc = v * v + 4.0 * r * power_w
    limited = disc < 0.0
    # Beyond the power limit (no real root) the battery gives its most, V²/(4·R), at V/(2·R).
    i_b = np.where(limited, -v / (2.0 * r), 2.0 * power_w / (v + np.sqrt(np.maximum(disc, 0.0))))
    unmet = np.where(limited, power_w + v * v / (4.0 * r), 0.0)
    return i_b, extra_resistance_ohm * i_b * i_b, unmet


def boost_flows(
    params: PowerChainParams, speed_mps: Array, current_a: Array, iterations: int = 2
) -> SampleFlows:
    """Passive bridge and boost stage carrying |i| at |v| (regenerative, converter on).

    Args:
        params: The chain.
        speed_mps: |v_d| per sample (m/s).
        current_a: |i| per sample (A), the current the force asks for.
        iterations: Steps of the first duty-cycle inversion (the second, warm, takes 2).

    Returns:
        The flows; ``feasible`` marks samples with V_in > 0, 0 <= D <= D_max.
    """
    m, rect, boost, bat = params.machine, params.rectifier, params.boost, params.battery
    k = m.machine_constant_n_per_a
    r_c = m.coil_resistance_ohm
    r_on = rect.diode.on_resistance_ohm
    v_in = k * speed_mps - (r_c + 2.0 * r_on) * current_a - rect.drop_v
    v_in_pos = np.maximum(v_in, 0.0)
    p_in = v_in_pos * current_a
    # The output voltage depends on what reaches the battery, which depends on the duty's
    # losses: solve at the lossless output voltage, then again (warm) at the corrected one.
    v_oc, r_b = bat.open_circuit_voltage_v, bat.internal_resistance_ohm
    v_o = v_oc + r_b * bat.current_for_terminal_power(p_in)
    avg, needs_negative = boost_at_input_current(
        current_a, v_in_pos, v_o, boost, iterations=iterations
    )
    v_o = v_oc + r_b * bat.current_for_terminal_power(p_in - avg.loss_w)
    avg, needs_negative = boost_at_input_current(
        current_a, v_in_pos, v_o, boost, iterations=2, start=avg.duty
    )
    duty = avg.duty
    # Scale the converter's losses to the asked current (the inversion leaves ~1e-7).
    drawn = avg.input_current_a
    scale = np.where(drawn > 0.0, current_a / np.where(drawn > 0.0, drawn, 1.0), 0.0)
    sw = avg.switch_loss_w * scale
    conv = (avg.inductor_loss_w + avg.diode_loss_w) * scale
    p_out = p_in - sw - conv
    i_b, _, unmet = _battery_side(p_out, bat)
    coil = r_c * current_a * current_a
    rect_loss = rect.drop_v * current_a + 2.0 * r_on * current_a * current_a
    feasible = (v_in > 0.0) & ~needs_negative & (duty <= boost.max_duty)
    return SampleFlows(
        duty=duty,
        machine_current_a=current_a,
        rectified_voltage_v=v_in_pos,
        mechanical_power_w=k * speed_mps * current_a,
        coil_loss_w=coil,
        rectifier_loss_w=rect_loss,
        switch_loss_w=sw,
        converter_loss_w=conv,
        battery_internal_loss_w=bat.internal_resistance_ohm * i_b * i_b,
        harvested_power_w=bat.open_circuit_voltage_v * i_b,
        battery_current_a=i_b,
        unmet_power_w=unmet,
        synchronous=np.zeros(current_a.shape, dtype=bool),
        feasible=feasible,
    )


def direct_current_a(params: PowerChainParams, speed_mps: Array) -> Array:
    """Current of the bridge straight on the battery at |v| (A): zero in the dead zone."""
    m, rect, bat = params.machine, params.rectifier, params.battery
    emf = m.machine_constant_n_per_a * speed_mps
    return np.maximum(emf - rect.drop_v - bat.open_circuit_voltage_v, 0.0) / (
        params.loop_resistance_ohm + bat.internal_resistance_ohm
    )


def direct_flows(params: PowerChainParams, speed_mps: Array, current_a: Array) -> SampleFlows:
    """Passive bridge straight on the battery carrying |i| (regenerative, converter off).

    Args:
        params: The chain.
        speed_mps: |v_d| per sample (m/s).
        current_a: |i| per sample (A).

    Returns:
        The flows; ``feasible`` marks samples whose current is the circuit's own.
    """
    m, rect, bat = params.machine, params.rectifier, params.battery
    k = m.machine_constant_n_per_a
    r_c = m.coil_resistance_ohm
    i_own = direct_current_a(params, speed_mps)
    coil = r_c * current_a * current_a
    rect_loss = rect.drop_v * current_a + rect.resistance_ohm * current_a * current_a
    mech = k * speed_mps * current_a
    i_b, _, unmet = _battery_side(mech - coil - rect_loss, bat)
    feasible = np.abs(current_a - i_own) <= 1e-6 * (1.0 + i_own)
    return SampleFlows(
        duty=np.zeros_like(current_a),
        machine_current_a=current_a,
        rectified_voltage_v=bat.open_circuit_voltage_v + bat.internal_resistance_ohm * i_b,
        mechanical_power_w=mech,
        coil_loss_w=coil,
        rectifier_loss_w=rect_loss,
        switch_loss_w=np.zeros_like(current_a),
        converter_loss_w=np.zeros_like(current_a),
        battery_internal_loss_w=bat.internal_resistance_ohm * i_b * i_b,
        harvested_power_w=bat.open_circuit_voltage_v * i_b,
        battery_current_a=i_b,
        unmet_power_w=unmet,
        synchronous=np.zeros(current_a.shape, dtype=bool),
        feasible=feasible,
    )


def synchronous_flows(
    params: PowerChainParams, velocity_mps: Array, force_n: Array
) -> SampleFlows:
    """H-bridge and bidirectional converter making force F at velocity v (either direction).

    The DC link sits at the battery's terminal voltage, or higher when the bridge needs
    more (the converter boosts from the battery, duty 1 − V_batt/V_link). Without the
    converter the link is the battery and ``feasible`` is False where the bridge would
    need more voltage than the battery gives.

    Args:
        params: The chain.
        velocity_mps: v_d per sample (m/s).
        force_n: F per sample (N).

    Returns:
        The flows.
    """
    m, rect, boost, bat = params.machine, params.rectifier, params.boost, params.battery
    k = m.machine_constant_n_per_a
    i = force_n / k
    coil = m.coil_resistance_ohm * i * i
    v_t = k * velocity_mps - m.coil_resistance_ohm * i
    bridge = 2.0 * rect.switch_resistance_ohm * i * i
    p_link = force_n * velocity_mps - coil - bridge
    need_v = np.abs(v_t) + 2.0 * rect.switch_resistance_ohm * np.abs(i)
    if params.converter_enabled:
        r_x = boost.inductor_resistance_ohm + boost.switch_resistance_ohm
        i_b, _, unmet = _battery_side(p_link, bat, r_x)
        v_bt = bat.open_circuit_voltage_v + bat.internal_resistance_ohm * i_b
        v_link = np.maximum(v_bt, need_v)
        duty = 1.0 - v_bt / v_link
        sw = boost.switch_resistance_ohm * i_b * i_b
        conv = boost.inductor_resistance_ohm * i_b * i_b
        feasible = duty <= boost.max_duty
    else:
        i_b, _, unmet = _battery_side(p_link, bat)
        v_link = bat.open_circuit_voltage_v + bat.internal_resistance_ohm * i_b
        duty = np.zeros_like(i)
        sw = conv = np.zeros_like(i)
        feasible = need_v <= v_link
    return SampleFlows(
        duty=duty,
        machine_current_a=np.abs(i),
        rectified_voltage_v=v_link,
        mechanical_power_w=force_n * velocity_mps,
        coil_loss_w=coil,
        rectifier_loss_w=bridge,
        switch_loss_w=sw,
        converter_loss_w=conv,
        battery_internal_loss_w=bat.internal_resistance_ohm * i_b * i_b,
        harvested_power_w=bat.open_circuit_voltage_v * i_b,
        battery_current_a=i_b,
        unmet_power_w=unmet,
        synchronous=np.ones(i.shape, dtype=bool),
        feasible=feasible & (unmet == 0.0),
    )


def select(mask: BoolArray, a: SampleFlows, b: SampleFlows) -> SampleFlows:
    """Per sample: ``a`` where mask, else ``b``."""
    return SampleFlows(
        **{
            name: np.where(mask, getattr(a, name), getattr(b, name))
            for name in SampleFlows.__dataclass_fields__
        }
    )


def zero_flows(shape: tuple[int, ...], duty: float, rectified_voltage_v: float) -> SampleFlows:
    """No current: the machine is open or in its dead band."""
    z = np.zeros(shape)
    return SampleFlows(
        duty=np.full(shape, duty),
        machine_current_a=z,
        rectified_voltage_v=np.full(shape, rectified_voltage_v),
        mechanical_power_w=z,
        coil_loss_w=z,
        rectifier_loss_w=z,
        switch_loss_w=z,
        converter_loss_w=z,
        battery_internal_loss_w=z,
        harvested_power_w=z,
        battery_current_a=z,
        unmet_power_w=z,
        synchronous=np.zeros(shape, dtype=bool),
        feasible=np.ones(shape, dtype=bool),
    )
