"""Figures of the harvest study (PNG, matplotlib's Agg canvas; no pyplot state).

Each ``plot_*`` function draws one figure from plain arrays and returns the path written;
:func:`draw_harvest_figures` computes what they need (oracle curves, the extra runs for the
spectrum and the time series, the PSD reverse check) and draws them all.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import scipy.signal
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quarter_car_node import oracle
from quarter_car_node.integrator import BlockResult, simulate
from quarter_car_node.model import BodeCurve, bode
from quarter_car_node.vehicle import VehicleParams
from regen_suspension.study.harvest import (
    CURVE_SPEEDS_KMH,
    KMH,
    SAMPLES_PER_M,
    SPECTRUM_SPEEDS_KMH,
    HarvestRow,
    cell_roads,
)
from road_profile_node import iso8608
from road_profile_node.road import (
    RoadSpec,
    check_profile_psd,
    classify_profile,
    welch_psd,
)

FloatArray = npt.NDArray[np.float64]

_DPI = 120


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=_DPI)
    return path


def _rows_at(rows: Sequence[HarvestRow], **match: object) -> list[HarvestRow]:
    return [r for r in rows if all(getattr(r, k) == v for k, v in match.items())]


def _ci(row: HarvestRow) -> float:
    return 0.0 if math.isnan(row.mean_ci95_w) else row.mean_ci95_w


def plot_power_vs_phi0(
    path: Path,
    rows: Sequence[HarvestRow],
    phi0_grid: FloatArray,
    curves: dict[float, FloatArray],
) -> Path:
    """Mean power against Φ0, log-log, a line (oracle) and markers (Monte-Carlo) per speed."""
    fig = Figure(figsize=(7.0, 5.0))
    ax = fig.add_subplot()
    for i, (speed, curve) in enumerate(sorted(curves.items())):
        color = f"C{i}"
        ax.loglog(phi0_grid, curve, color=color, label=f"{speed:g} km/h (oracle)")
        pts = _rows_at(rows, speed_kmh=speed)
        if pts:
            ax.errorbar(
                [r.phi0 for r in pts],
                [r.mean_w for r in pts],
                yerr=[_ci(r) for r in pts],
                fmt="o",
                color=color,
                ms=4,
                capsize=3,
            )
    for letter, phi0 in iso8608.ROAD_CLASS_PHI0.items():
        if phi0_grid[0] <= phi0 <= phi0_grid[-1]:
            ax.axvline(phi0, color="0.85", lw=0.8, zorder=0)
            ax.text(phi0, ax.get_ylim()[1], letter, ha="center", va="bottom", fontsize=8)
    ax.set_xlabel("road roughness Φ0 (m³/rad)")
    ax.set_ylabel("mean damper power (W)")
    ax.set_title("Harvestable power against road roughness", pad=16)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_power_vs_speed(
    path: Path,
    rows: Sequence[HarvestRow],
    speeds_kmh: FloatArray,
    curves: dict[str, FloatArray],
) -> Path:
    """Mean power against speed, a line (oracle) and markers (Monte-Carlo) per class."""
    fig = Figure(figsize=(7.0, 5.0))
    ax = fig.add_subplot()
    for i, (letter, curve) in enumerate(curves.items()):
        color = f"C{i}"
        ax.semilogy(speeds_kmh, curve, color=color, marker=".", label=f"class {letter} (oracle)")
        pts = _rows_at(rows, road_class=letter)
        if pts:
            ax.errorbar(
                [r.speed_kmh for r in pts],
                [r.mean_w for r in pts],
                yerr=[_ci(r) for r in pts],
                fmt="o",
                color=color,
                mfc="none",
                ms=6,
                capsize=3,
            )
    ax.set_xlabel("speed (km/h)")
    ax.set_ylabel("mean damper power (W)")
    ax.set_title("Harvestable power against speed (markers: Monte-Carlo ± 95 %)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


@dataclass(frozen=True)
class PowerSpectrum:
    """Spectrum of P(t) − mean at one speed: Welch estimate and oracle (W²/Hz)."""

    speed_kmh: float
    f_welch_hz: FloatArray
    g_welch: FloatArray
    f_oracle_hz: FloatArray
    g_oracle: FloatArray


def plot_power_spectra(path: Path, spectra: Sequence[PowerSpectrum]) -> Path:
    """Spectrum of P(t) at several speeds: Welch of one run and the oracle."""
    fig = Figure(figsize=(7.0, 5.0))
    ax = fig.add_subplot()
    for i, sp in enumerate(spectra):
        color = f"C{i}"
        keep = sp.f_welch_hz > 0
        ax.loglog(
            sp.f_welch_hz[keep],
            sp.g_welch[keep],
            color=color,
            alpha=0.5,
            lw=0.8,
            label=f"{sp.speed_kmh:g} km/h, one run (Welch)",
        )
        keep = (sp.f_oracle_hz > 0) & (sp.g_oracle > 0)
        ax.loglog(
            sp.f_oracle_hz[keep],
            sp.g_oracle[keep],
            color=color,
            lw=1.6,
            ls="--",
            label=f"{sp.speed_kmh:g} km/h, oracle",
        )
    ax.axvline(100.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlim(0.1, 500.0)
    top = max(float(np.max(sp.g_oracle)) for sp in spectra)
    ax.set_ylim(top * 1e-6, top * 10)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of P(t) − E[P] (W²/Hz)")
    ax.set_title("Spectrum of the damper power, class C")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_bode(path: Path, curves: dict[str, BodeCurve]) -> Path:
    """Bode plots (magnitude and phase) of the road-to-body, -wheel and -travel responses."""
    fig = Figure(figsize=(7.0, 6.0))
    ax_mag, ax_ph = fig.subplots(2, 1, sharex=True)
    labels = {"body": "body Y1/Y0", "wheel": "wheel Y2/Y0", "travel": "travel (Y1 − Y2)/Y0"}
    for key, curve in curves.items():
        ax_mag.semilogx(curve.f_hz, curve.magnitude_db, label=labels.get(key, key))
        ax_ph.semilogx(curve.f_hz, curve.phase_deg, label=labels.get(key, key))
    ax_mag.set_ylabel("magnitude (dB)")
    ax_ph.set_ylabel("phase (°)")
    ax_ph.set_xlabel("frequency (Hz)")
    ax_mag.set_title("Quarter car: road to body, wheel and suspension travel")
    for ax in (ax_mag, ax_ph):
        ax.grid(True, which="both", alpha=0.3)
    ax_mag.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_time_series(
    path: Path, result: BlockResult, start: int, stop: int, analytic_mean_w: float, title: str
) -> Path:
    """Road, body, wheel, travel and power over a window of one run."""
    t = result.time_s[start:stop] - result.time_s[start]
    series = [
        ("road y0 (mm)", 1e3 * result.road_elevation_m[start:stop]),
        ("body y1 (mm)", 1e3 * result.body_position_m[start:stop]),
        ("wheel y2 (mm)", 1e3 * result.wheel_position_m[start:stop]),
        ("travel y1 − y2 (mm)", 1e3 * result.suspension_travel_m[start:stop]),
        ("damper power (W)", result.damper_power_w[start:stop]),
    ]
    fig = Figure(figsize=(8.0, 8.0))
    axes = fig.subplots(len(series), 1, sharex=True)
    for ax, (label, y) in zip(axes, series, strict=True):
        ax.plot(t, y, lw=0.8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].axhline(
        analytic_mean_w, color="C3", ls="--", lw=1.0, label=f"oracle mean {analytic_mean_w:.1f} W"
    )
    axes[-1].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_psd_check(
    path: Path, omega: FloatArray, phi_estimate: FloatArray, spec: RoadSpec, letter: str
) -> Path:
    """Welch PSD of a generated road against its target and the class limits."""
    fig = Figure(figsize=(7.0, 5.0))
    ax = fig.add_subplot()
    keep = (omega >= spec.omega_min) & (omega <= spec.omega_max)
    ax.loglog(omega[keep], phi_estimate[keep], color="C0", lw=0.8, label="Welch estimate")
    grid = np.logspace(
        math.log10(max(spec.omega_min, float(omega[keep][0]))), math.log10(spec.omega_max), 200
    )
    ax.loglog(grid, spec.psd(grid), color="C3", lw=1.5, label=f"target, class {letter}")
    lo, hi = iso8608.class_limits(letter)
    ratio = spec.psd(grid) / spec.phi0
    if lo > 0:
        ax.loglog(grid, lo * ratio, color="0.5", ls="--", lw=0.8, label="class limits")
    if math.isfinite(hi):
        ax.loglog(grid, hi * ratio, color="0.5", ls="--", lw=0.8)
    ax.set_xlabel("angular wavenumber Ω (rad/m)")
    ax.set_ylabel("displacement PSD Φ (m³/rad)")
    ax.set_title("Reverse check: PSD of a generated road against its target")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def power_spectrum_of_run(
    power_w: FloatArray, dt_s: float, segment_s: float = 20.0
) -> tuple[FloatArray, FloatArray]:
    """One-sided Welch PSD (W²/Hz) of P(t) − mean, Hann segments of ``segment_s``."""
    nperseg = int(min(power_w.size, round(segment_s / dt_s)))
    f, g = scipy.signal.welch(
        power_w - power_w.mean(), fs=1.0 / dt_s, nperseg=nperseg, detrend="constant"
    )
    return np.asarray(f, dtype=np.float64), np.asarray(g, dtype=np.float64)


def draw_harvest_figures(
    out_dir: Path,
    rows: Sequence[HarvestRow],
    vehicle: VehicleParams,
    seed: int,
    length_m: float,
    spectrum_class: str = "C",
) -> tuple[list[Path], dict[str, float]]:
    """Draw every figure of the harvest study; return the paths and the named checks."""
    files: list[Path] = []
    notes: dict[str, float] = {}
    speeds = sorted({r.speed_kmh for r in rows})
    letters = list(dict.fromkeys(r.road_class for r in rows))

    # E[P] is proportional to Φ0: one oracle integral per speed, at unit Φ0.
    unit = RoadSpec(1e-6)

    def per_unit_phi0(speed_kmh: float) -> float:
        return oracle.expected_damper_power_w(vehicle, unit, speed_kmh * KMH) / 1e-6

    phi0s = [iso8608.phi0_for_class(x) for x in letters]
    phi0_grid = np.logspace(math.log10(min(phi0s) / 2), math.log10(max(phi0s) * 2), 60)
    phi0_curves = {v: per_unit_phi0(v) * phi0_grid for v in speeds}
    files.append(plot_power_vs_phi0(out_dir / "power_vs_phi0.png", rows, phi0_grid, phi0_curves))
    speed_grid = np.asarray(CURVE_SPEEDS_KMH)
    per_speed = np.array([per_unit_phi0(v) for v in speed_grid])
    speed_curves = {x: per_speed * iso8608.phi0_for_class(x) for x in letters}
    files.append(
        plot_power_vs_speed(out_dir / "power_vs_speed.png", rows, speed_grid, speed_curves)
    )

    # Spectrum of P(t): one run of class C at each spectrum speed (the 60 km/h run is the
    # study's own first run of that cell when C at 60 km/h is in the study).
    spectra = []
    series_cell = None
    for kmh in SPECTRUM_SPEEDS_KMH:
        cell = cell_roads(spectrum_class, kmh, 1, length_m, seed, vehicle)
        result = simulate(vehicle, cell.roads, cell.dt_s)
        power = result.damper_power_w[0, cell.n_lead :]
        f, g = power_spectrum_of_run(power, cell.dt_s)
        f_or, g_or = oracle.damper_power_psd(vehicle, cell.spec, cell.speed_mps, df_hz=0.02)
        spectra.append(PowerSpectrum(kmh, f, g, f_or, g_or))
        cum = np.cumsum(g_or)
        key = f"spectrum_{kmh:g}"
        notes[f"{key}_median_hz"] = float(f_or[np.searchsorted(cum, 0.5 * cum[-1])])
        notes[f"{key}_below_100hz"] = float(np.interp(100.0, f_or, cum) / cum[-1])
        notes[f"{key}_band_top_hz"] = cell.speed_mps * cell.spec.omega_max / (2 * math.pi)
        if kmh == 60.0:
            series_cell = (cell, result)
    files.append(plot_power_spectra(out_dir / "power_spectrum.png", spectra))

    files.append(plot_bode(out_dir / "bode.png", bode(vehicle, np.logspace(-1, 2, 400))))

    assert series_cell is not None
    cell, result = series_cell
    single = simulate(vehicle, cell.roads[0], cell.dt_s)
    window = round(5.0 / cell.dt_s)
    analytic = oracle.expected_damper_power_w(vehicle, cell.spec, cell.speed_mps)
    files.append(
        plot_time_series(
            out_dir / "time_series.png",
            single,
            cell.n_lead,
            cell.n_lead + window,
            analytic,
            f"Class {spectrum_class} at 60 km/h: the first 5 s after the lead-in",
        )
    )

    z = cell.roads[0, cell.n_lead :]
    omega, phi = welch_psd(z, SAMPLES_PER_M)
    check = check_profile_psd(cell.spec, z, SAMPLES_PER_M)
    fitted = classify_profile(z, SAMPLES_PER_M)
    notes["psd_median_ratio"] = check.median_ratio
    notes["psd_max_log_deviation"] = check.max_log_deviation
    notes["psd_fitted_phi0"] = fitted.phi0
    files.append(
        plot_psd_check(out_dir / "road_psd_check.png", omega, phi, cell.spec, spectrum_class)
    )
    return files, notes
