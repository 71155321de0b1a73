"""docs/model.md states the model: its numbers are what the code computes, its sections exist.

Each check formats a value computed from the code's defaults as the document prints it and
asserts the document contains that text (whitespace collapsed, so a wrapped line still
matches). A change of a default or of the physics that moves a stated number fails here
with the number the document should now state.
"""

from __future__ import annotations

import ast
import io
import math
import re
import tokenize
from collections.abc import Iterator
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

DOC = Path("docs") / "model.md"
SECTION = re.compile(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", re.MULTILINE)
CITATION = re.compile(r"docs/model\.md(\s*)(§(\d+(?:\.\d+)?))?")
SPEC_CITATION = re.compile(r"\bSPEC\b")
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _text(repo_root: Path) -> str:
    return (repo_root / DOC).read_text(encoding="utf-8")


def _flat(text: str) -> str:
    return " ".join(text.split())


@pytest.fixture(scope="module")
def doc(repo_root: Path) -> str:
    return _flat(_text(repo_root))


def _minus(text: str) -> str:
    return text.replace("-", "−")


def _sci(x: float, digits: int) -> str:
    """7.0288·10⁷ for digits = 4 (as the document writes powers of ten)."""
    exponent = math.floor(math.log10(abs(x)))
    mantissa = x / 10.0**exponent
    return f"{_minus(f'{mantissa:.{digits}f}')}·10{str(exponent).translate(_SUPERSCRIPT)}"


def _states(doc: str, *texts: str) -> None:
    for text in texts:
        flat = _flat(text)
        assert flat in doc, f"docs/model.md should state {flat!r}"


# --------------------------------------------------------------------------- sections


def _python_files(repo_root: Path) -> list[Path]:
    return sorted(
        p
        for top in ("src", "tests")
        for p in (repo_root / top).rglob("*.py")
        if not {"build", "install", "log"} & set(p.relative_to(repo_root).parts)
        and p.resolve() != Path(__file__).resolve()  # this file names the forms it checks
    )


def test_every_section_cited_exists(repo_root: Path) -> None:
    text = _text(repo_root)
    sections = set(SECTION.findall(text))
    assert {"1", "1.4", "5.5", "11"} <= sections
    internal = set(re.findall(r"§(\d+(?:\.\d+)?)", text))
    assert internal <= sections, f"docs/model.md cites missing sections {internal - sections}"
    cited = 0
    for path in _python_files(repo_root):
        for match in CITATION.finditer(path.read_text(encoding="utf-8")):
            where = f"{path.relative_to(repo_root)}: {match.group(0)!r}"
            assert match.group(2) and match.group(1) == " ", (
                f"{where}: cite as 'docs/model.md §n.m'"
            )
            assert match.group(3) in sections, f"{where}: no such section in docs/model.md"
            cited += 1
    assert cited > 50


def _prose(path: Path) -> Iterator[tuple[int, str]]:
    """The docstrings and comments of a Python file, with their line numbers."""
    source = path.read_text(encoding="utf-8")
    for node in ast.walk(ast.parse(source)):
        if (
            isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str)
        ):
            yield node.lineno, node.value.value
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            yield token.start[0], token.string


def test_docstrings_cite_the_repository_not_an_outside_spec(repo_root: Path) -> None:
    found = [
        f"{path.relative_to(repo_root)}:{line}"
        for path in _python_files(repo_root)
        for line, text in _prose(path)
        if SPEC_CITATION.search(text)
    ]
    assert not found, f"cite docs/model.md §n.m instead of SPEC in {found}"


# --------------------------------------------------------------------------- 1. road


def test_road_numbers(doc: str) -> None:
    from road_profile_node import iso8608
    from road_profile_node.config import RoadConfig
    from road_profile_node.drive import RoughnessSchedule
    from road_profile_node.road import ISO_BAND_RAD_PER_M, RoadSpec

    letters = iso8608.CLASS_LETTERS
    phi0 = [iso8608.phi0_for_class(c) for c in letters]
    gd = [iso8608.gd_n0_from_phi0(p) / 1e-6 for p in phi0]
    _states(
        doc,
        "| Φ0 (10⁻⁶ m³/rad) | " + " | ".join(f"{p / 1e-6:g}" for p in phi0) + " |",
        "| Gd(n0) (10⁻⁶ m³), from Φ0 | "
        + " | ".join(f"{g:.3g}" if g < 1000 else f"{g:.0f}" for g in gd)
        + " |",
        f"that is {gd[0]:.1f}·10⁻⁶ m³",
        f"the factor 50/π ≈ {gd[0]:.1f} against 16",
    )
    spec = RoadSpec(iso8608.phi0_for_class("C"))
    defaults = {f.name: f.default for f in fields(RoadSpec)}
    midpoint = RoadSpec(spec.phi0, amplitude_rule="midpoint")
    deficit = 1.0 - 0.5 * float(np.sum(midpoint.amplitudes() ** 2)) / midpoint.variance()
    cell_ratio = (midpoint.amplitudes() / spec.amplitudes()) ** 2 - 1.0
    lo, hi = ISO_BAND_RAD_PER_M
    _states(
        doc,
        f"Ω_min = {defaults['omega_min']:g} to Ω_max = {defaults['omega_max']:g} rad/m",
        f"{lo:.3g} to {hi:.3g} rad/m",
        f"default {defaults['d_omega']:g} rad/m",
        f"K = {spec.n_components} components",
        f"up to {100 * float(np.max(np.abs(cell_ratio))):.0f} %",
        f"its variance is {100 * deficit:.1f} % below",
        f"L = 2π/ΔΩ ({2 * math.pi / spec.step:.0f} m",
        f"σ = {math.sqrt(spec.variance()):.4f} m (σ² = {spec.variance() / 1e-3:.5f}·10⁻³ m²)",
        f"L_t = {RoughnessSchedule.uniform(1.0).transition_m:g} m",
    )
    config = RoadConfig()
    v = config.speed_kmh / 3.6
    rate = config.physics_rate_hz
    _states(
        doc,
        f"N = {config.timing.samples}: {config.exchange_rate_hz:g} blocks per second",
        f"default {config.speed_kmh:g} km/h",
        f"spans {v * spec.omega_min / (2 * math.pi):.3g} to "
        f"{v * spec.omega_max / (2 * math.pi):.3g} Hz",
        f"default {rate / 1000:g} kHz and Ω_max = {spec.omega_max:g} rad/m the speed must "
        f"stay below {3.6 * math.pi * rate / spec.omega_max:.0f} km/h",
        f"{config.speed_kmh:g} km/h needs more than {v * spec.omega_max / math.pi:.0f} Hz",
        f"Nyquist {math.pi * 100:.0f} rad/m",
    )


# --------------------------------------------------------------------------- 2. car


def test_quarter_car_numbers(doc: str) -> None:
    from quarter_car_node.model import characteristic_polynomial, modes
    from quarter_car_node.vehicle import (
        DEFAULT_MECHANICAL_DAMPING_NS_PER_M,
        DEFAULT_VEHICLE,
        GRAVITY_MPS2,
    )

    v = DEFAULT_VEHICLE
    _states(
        doc,
        f"| sprung mass | m1 | {v.m1:g} kg |",
        f"| unsprung mass | m2 | {v.m2:g} kg |",
        f"| suspension stiffness | k1 | {v.k1:g} N/m |",
        f"| tyre stiffness | k2 | {v.k2:g} N/m |",
        f"| design suspension damping | c1 | {v.c1:g} N·s/m |",
        f"| tyre damping | c2 | {v.c2:g} N·s/m |",
        f"| c_mech | {DEFAULT_MECHANICAL_DAMPING_NS_PER_M:g} N·s/m |",
        f"(m1 + m2)·g = {v.static_tyre_load_n:.0f} N",
        f"g = {GRAVITY_MPS2} m/s²",
    )
    d = characteristic_polynomial(v)
    _states(
        doc,
        f"D(s) = {d[0]:.0f}·s⁴ + {d[1]:.0f}·s³ + {_sci(d[2], 4)}·s² + {_sci(d[3], 4)}·s + "
        f"{_sci(d[4], 4)}.",
    )
    m = modes(v)
    body, wheel = m.body, m.wheel
    open_machine = modes(v, DEFAULT_MECHANICAL_DAMPING_NS_PER_M)
    _states(
        doc,
        f"| body bounce | {body.natural_frequency_hz:.3f} Hz | {body.damped_frequency_hz:.3f} Hz"
        f" | {body.damping_ratio:.3f} |",
        f"| wheel hop | {wheel.natural_frequency_hz:.2f} Hz | {wheel.damped_frequency_hz:.2f} Hz"
        f" | {wheel.damping_ratio:.3f} |",
        f"about {body.natural_frequency_hz:.2f} Hz and {wheel.natural_frequency_hz:.1f} Hz",
        f"ζ = {open_machine.body.damping_ratio:.3f} (body) and "
        f"{open_machine.wheel.damping_ratio:.3f} (wheel)",
    )


# --------------------------------------------------------------------------- 3. oracle


def test_oracle_numbers(doc: str) -> None:
    from quarter_car_node import oracle
    from quarter_car_node.vehicle import DEFAULT_VEHICLE
    from regen_suspension.study.harvest import settle_time_s
    from road_profile_node.road import ISO_BAND_RAD_PER_M, RoadSpec

    v = DEFAULT_VEHICLE
    road = RoadSpec.from_class("C")
    speed = 60.0 / 3.6
    stats = oracle.ride_statistics(v, road, speed)
    closed = oracle.white_noise_mean_power_w(v, road.phi0, speed)
    _states(
        doc,
        f"| E[P] | {stats.mean_power_w:.2f} W |",
        f"| RMS of P(t) | {stats.rms_power_w:.1f} W |",
        f"| RMS damper velocity | {stats.rms_damper_velocity_mps:.4f} m/s |",
        f"| RMS W_k-weighted body acceleration | {stats.rms_weighted_body_acceleration_mps2:.3f}"
        " m/s² |",
        f"| RMS dynamic tyre load / static load | {stats.relative_tyre_load:.3f} |",
        f"| RMS suspension travel | {1000 * stats.rms_travel_m:.1f} mm |",
        f"Class C at 60 km/h gives {closed:.2f} W",
        f"lead-in of five time constants of the slowest mode ({settle_time_s(v):.2f} s",
    )

    def correction(spec: RoadSpec, kmh: float) -> float:
        s = kmh / 3.6
        band = oracle.expected_damper_power_w(v, spec, s)
        return band / oracle.white_noise_mean_power_w(v, spec.phi0, s) - 1.0

    iso = RoadSpec(road.phi0, omega_min=ISO_BAND_RAD_PER_M[0], omega_max=ISO_BAND_RAD_PER_M[1])
    at_60, at_10, iso_60 = correction(road, 60.0), correction(road, 10.0), correction(iso, 60.0)
    _states(
        doc,
        f"{_sci(at_60, 1)} at 60 km/h, {_minus(f'{100 * at_10:.2f}')} % at 10 km/h",
        f"on the ISO band of §1.3 it is {_sci(iso_60, 1)} at 60 km/h",
    )
    # The tail estimate 2·c·k2/(3π·m2²·(v·Ω_max)³) is "about" the deficit at 10 km/h.
    top = 10.0 / 3.6 * road.omega_max
    tail = 2.0 * v.c1 * v.k2 / (3.0 * math.pi * v.m2**2 * top**3)
    assert tail == pytest.approx(-at_10, rel=0.15)


# --------------------------------------------------------------------------- 5. chain


def test_power_chain_numbers(doc: str) -> None:
    from boost_converter_node.averaged import low_current_input_resistance_ohm
    from boost_converter_node.components import BatteryParams
    from boost_converter_node.emulation import (
        direct_damping_ns_per_m,
        direct_dead_band_mps,
        emulation_range,
    )
    from boost_converter_node.params import MIN_PERIODS_PER_SAMPLE, PowerChainParams
    from quarter_car_node.vehicle import DEFAULT_VEHICLE
    from road_profile_node.config import RoadConfig

    p = PowerChainParams()
    m, rect, boost, bat = p.machine, p.rectifier, p.boost, p.battery
    k = m.machine_constant_n_per_a
    tau = m.coil_inductance_h / m.coil_resistance_ohm
    _states(
        doc,
        f"K·I_max = {m.force_limit_n:.0f} N",
        f"K²/R_coil = {m.short_circuit_damping_ns_per_m:.0f} N·s/m",
        f"L/R = {1000 * tau:g} ms (a pole near {1 / (2 * math.pi * tau):.0f} Hz)",
        f"= {direct_damping_ns_per_m(p):.0f} N·s/m and the dead zone v_dz = (OCV + 2·V_f)/K = "
        f"{direct_dead_band_mps(p):.3f} m/s",
        f"the bridge's own dead band 2·V_f/K = {rect.drop_v / k:.3f} m/s",
        f"at least {MIN_PERIODS_PER_SAMPLE:g} PWM periods per physics sample",
        f"{boost.switching_frequency_hz / RoadConfig().physics_rate_hz:.0f} at the defaults",
    )
    r = emulation_range(p, DEFAULT_VEHICLE.c1)
    lossless = 2 * boost.inductance_h * boost.switching_frequency_hz / boost.max_duty**2
    _states(
        doc,
        f"emulating c1 = {DEFAULT_VEHICLE.c1:g} N·s/m takes R_in = {r.input_resistance_ohm:.3f} Ω",
        f"D_0 = {r.low_velocity_duty:.3f}",
        f"v_max = {r.max_velocity_mps:.3f} m/s",
        f"R_in,min = {low_current_input_resistance_ohm(boost.max_duty, boost):.3f} Ω",
        f"2·L·f/D_max² is {lossless:.3f} Ω",
        f"c_max = {r.max_damping_ns_per_m:.0f} N·s/m",
        f"covers c1 at {m.force_limit_n / DEFAULT_VEHICLE.c1:.1f} m/s",
        f"({bat.max_power_w:.0f} W for the default battery)",
    )
    for name, preset in (
        ("`lead_acid_12v()` (the default)", BatteryParams.lead_acid_12v()),
        ("`nimh_hybrid_pack()` (168 cells)", BatteryParams.nimh_hybrid_pack()),
        ("`li_ion_ev_pack()`", BatteryParams.li_ion_ev_pack()),
    ):
        _states(
            doc,
            f"| {name} | {preset.open_circuit_voltage_v:g} V | "
            f"{preset.internal_resistance_ohm:g} Ω | {preset.capacity_ah:g} A·h | "
            f"{preset.initial_soc:g} | {preset.current_limit_a:g} A |",
        )
    _states(
        doc,
        f"| machine K, R_coil, L_coil, I_max | {k:g} N/A, {m.coil_resistance_ohm:g} Ω, "
        f"{1000 * m.coil_inductance_h:g} mH, {m.current_limit_a:g} A |",
        f"| bridge diodes V_f, R_on; H-bridge R_sw; filter C_f | "
        f"{rect.diode.forward_voltage_v:g} V, {rect.diode.on_resistance_ohm:g} Ω; "
        f"{rect.switch_resistance_ohm:g} Ω; {1000 * rect.filter_capacitance_f:g} mF |",
        f"| boost L, R_L, R_sw, diode, C_o, f_sw, D_max | {1e6 * boost.inductance_h:g} µH, "
        f"{boost.inductor_resistance_ohm:g} Ω, {boost.switch_resistance_ohm:g} Ω, "
        f"{boost.diode.forward_voltage_v:g} V / {boost.diode.on_resistance_ohm:g} Ω, "
        f"{1000 * boost.output_capacitance_f:g} mF, {boost.switching_frequency_hz / 1000:g} kHz, "
        f"{boost.max_duty:g} |",
        f"| battery | {bat.open_circuit_voltage_v:g} V lead-acid, "
        f"{bat.internal_resistance_ohm:g} Ω, {bat.capacity_ah:g} A·h, SOC {bat.initial_soc:g}, "
        f"{bat.current_limit_a:g} A |",
    )


def test_reference_circuit_values(doc: str) -> None:
    from boost_converter_node.reference import (
        THESIS_FIGURES,
        UNCALIBRATED_VALUES,
        ReferenceValues,
    )

    cal, unc = ReferenceValues(), UNCALIBRATED_VALUES
    _states(
        doc,
        f"| source resistance R_s | {cal.source_resistance_ohm:g} Ω |",
        f"| {unc.source_resistance_ohm:g} Ω | a small PM generator's winding |",
        f"| diode knee V_f | {cal.diode.forward_voltage_v:g} V |",
        f"| {unc.diode.forward_voltage_v:g} V | silicon |",
        f"| boost inductance L | {1000 * cal.boost_inductance_h:g} mH |",
        f"| {1000 * unc.boost_inductance_h:g} mH | CCM on the battery",
        f"| filter capacitance C_f | {1e6 * cal.filter_capacitance_f:g} µF |",
        f"| {1000 * unc.filter_capacitance_f:g} mF | as the output capacitor |",
        f"| diode slope R_on | {cal.diode.on_resistance_ohm:g} Ω | fixed | "
        f"{unc.diode.on_resistance_ohm:g} Ω |",
        f"| inductor resistance R_L | {cal.boost_inductor_resistance_ohm:g} Ω | fixed | "
        f"{unc.boost_inductor_resistance_ohm:g} Ω |",
        f"| switch on-resistance R_sw | {cal.switch_resistance_ohm:g} Ω | fixed | "
        f"{unc.switch_resistance_ohm:g} Ω |",
        f"a {cal.source_frequency_hz:g} Hz sine source of {cal.source_amplitude_v:g} V amplitude",
        f"({cal.switching_frequency_hz / 1000:g} kHz, D = {cal.duty:g})",
    )
    printed = {f.label: f.printed for f in THESIS_FIGURES}
    _states(
        doc,
        f"| {printed['A v_out_v']}, {printed['A load_power_w']} |",
        f"| {printed['B v_out_v']}, {printed['B load_power_w']} |",
        f"| {printed['B-battery charging_power_w']} (read as the mean power into the OCV) |",
    )


# --------------------------------------------------------------------------- 7. controller


def test_controller_numbers(doc: str) -> None:
    from harvest_controller.controller import ControllerParams, HarvestController
    from harvest_controller.decision import Preference
    from harvest_controller.laws import (
        COMFORT_WEIGHTS,
        HANDLING_WEIGHTS,
        design_lqr,
        optimal_passive_damping,
    )
    from harvest_controller.plant import LinearLaw
    from harvest_controller.roughness import RoughnessEstimator

    params = ControllerParams()
    v, c_mech = params.vehicle, params.mechanical_damping_ns_per_m
    chain = params.chain
    k = chain.machine.machine_constant_n_per_a

    rp, dp = params.roughness, params.decision
    _states(
        doc,
        f"over {rp.band_hz[0]:g}-{rp.band_hz[1]:g} Hz (`band_hz`, a Butterworth band-pass of "
        f"prototype order {rp.filter_order}",
        f"`window_s` = {rp.window_s:g} s",
        f"`settle_s` = {rp.settle_s:g} s",
        f"`soc_ceiling` ({dp.soc_ceiling:.2f})",
        f"`soc_floor` ({dp.soc_floor:.2f})",
        f"`soc_hysteresis` ({dp.soc_hysteresis:.2f})",
        f"`rough_on_phi0` ({dp.rough_on_phi0 / 1e-6:g}·10⁻⁶ m³/rad",
        f"`rough_off_phi0` ({dp.rough_off_phi0 / 1e-6:g}·10⁻⁶",
        f"`min_dwell` ({dp.min_dwell_s:g} s)",
    )

    speed = 60.0 / 3.6

    def unit(c: float) -> float:
        return RoughnessEstimator(v, c, params.dt_s, kernel="reference").unit_variance(
            speed, LinearLaw()
        )

    at_c1 = unit(v.c1)
    _states(
        doc,
        f"changes by {100 * (unit(300.0) / at_c1 - 1):.1f} % between the open machine on a "
        "300 N·s/m damper",
        f"by {100 * (1 - unit(8300.0) / at_c1):.1f} % for an extreme 8300 N·s/m damper",
    )

    controller = HarvestController(params)
    bounds = (0.3 * v.c1, 3.0 * v.c1)
    comfort = controller.regen_damping_ns_per_m(Preference.COMFORT)
    c_sc = k * k / chain.loop_resistance_ohm
    _states(
        doc,
        f"(bounded to 0.3·c1 … 3·c1): {comfort + c_mech:.1f} N·s/m, so c_e = {comfort:.1f} N·s/m",
        f"the RMS dynamic tyre load, {optimal_passive_damping(v, 'handling', bounds):.0f} N·s/m; "
        f"c_e is clamped to c_max, {controller.regen_damping_ns_per_m(Preference.HANDLING):.0f}"
        " N·s/m",
        f"c_sc = K²/(R_coil + 2·R_on) = {c_sc:.0f} N·s/m",
        f"c_e = √(c_mech² + c_sc·c_mech) − c_mech = "
        f"{controller.regen_damping_ns_per_m(Preference.BATTERY_SAVING):.1f} N·s/m",
    )

    def gains(g: tuple[float, ...]) -> str:
        return (
            "[" + ", ".join(_minus(f"{x:.0f}" if abs(x) >= 1000 else f"{x:.1f}") for x in g) + "]"
        )

    def weights(w: object) -> str:
        names = ("body_acceleration", "tyre_load", "travel", "force")
        return " | ".join(f"{getattr(w, n):g}" for n in names)

    comfort_lqr = design_lqr(v, c_mech, COMFORT_WEIGHTS)
    handling_lqr = design_lqr(v, c_mech, HANDLING_WEIGHTS)
    assert controller.active_gains(Preference.COMFORT) == comfort_lqr.gains
    assert controller.active_gains(Preference.HANDLING) == handling_lqr.gains
    _states(
        doc,
        f"| comfort (and battery saving) | {weights(COMFORT_WEIGHTS)} | {gains(comfort_lqr.gains)}"
        f" | +{100 * (comfort_lqr.cost_truncated / comfort_lqr.cost_full - 1):.1f} % truncated, "
        f"+{100 * (comfort_lqr.cost / comfort_lqr.cost_full - 1):.1f} % refined |",
        f"| handling | {weights(HANDLING_WEIGHTS)} | {gains(handling_lqr.gains)} | "
        f"+{100 * (handling_lqr.cost_truncated / handling_lqr.cost_full - 1):.3f} % truncated |",
        f"a_ref = {COMFORT_WEIGHTS.acceleration_ref_mps2:g} m/s²",
        f"s_ref = {COMFORT_WEIGHTS.travel_ref_m:g} m",
        f"F_ref = {COMFORT_WEIGHTS.force_ref_n:g} N",
        f"c_sky = {params.skyhook_damping_ns_per_m:g} N·s/m by default",
        f"`force_velocity_sigmas` ({params.force_velocity_sigmas:g})",
    )

    from boost_converter_node.chain import PowerChain

    pc = PowerChain(chain)
    _states(
        doc,
        f"K·I_max = {chain.machine.force_limit_n:.0f} N and what the battery can supply",
        f"that is {pc.battery_force_limit_n(0.0):.0f} N at v = 0 and "
        f"{pc.battery_force_limit_n(0.234):.0f} N at 0.234 m/s",
    )


# --------------------------------------------------------------------------- 8. figures of merit


def test_weighting_numbers(doc: str) -> None:
    from quarter_car_node.iso2631 import WK, digital_weighting_sos, wk_magnitude

    _states(
        doc,
        f"| {WK.f1_hz:g} Hz | {WK.f2_hz:g} Hz | {WK.f3_hz:g} Hz | {WK.f4_hz:g} Hz | {WK.q4:g} | "
        f"{WK.f5_hz:g} Hz | {WK.q5:g} | {WK.f6_hz:g} Hz | {WK.q6:g} |",
    )
    f = np.array([1.0, 6.3, 10.0, 31.5])
    w = wk_magnitude(f)
    _states(
        doc,
        f"|W_k| = {w[0]:.3f} at 1 Hz, {w[1]:.3f} at 6.3 Hz, {w[2]:.3f} at 10 Hz, {w[3]:.3f} at "
        "31.5 Hz",
    )
    fs = 1000.0
    grid = np.linspace(0.1, 0.499 * fs, 20000)
    _, h = scipy.signal.sosfreqz(digital_weighting_sos(fs), worN=grid, fs=fs)
    error = float(np.max(np.abs(np.abs(h) - wk_magnitude(grid))))
    _states(doc, f"by at most {error:.4f} below the Nyquist frequency")
