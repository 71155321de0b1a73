"""Harvest study: how much power the suspension can give, by road class and speed.

The method and what it checks are docs/model.md §3.5.

For every ISO 8608 class and speed, ``reps`` independent roads of ``length_m`` are driven by
the passive quarter car in the time domain (the exact, vectorised integrator), and the mean
and RMS of the damper power P(t) = c1·v_d² are compared with the analytic oracle. Outputs
in the study directory:

* ``harvest.csv`` with the columns of :data:`HARVEST_COLUMNS`;
* ``harvest.md``, the same as a markdown table with the method and the checks;
* PNG figures (:mod:`regen_suspension.study.figures`).

Method details that matter for the numbers:

* Each road is preceded by a lead-in of five time constants of the slowest mode (the car
  starts at rest), driven but left out of the statistics.
* The road's wavenumber step is ΔΩ = min(0.01, 2π/(lead-in + length)) rad/m: a
  sum-of-sinusoids road repeats itself after 2π/ΔΩ (628 m at the default 0.01 rad/m), so
  a finer grid keeps every metre of a 1000 m run independent.
* Roads are sampled at 100 points per metre; the time step is dt = 1/(100·v).
* The 95 % interval of the mean is Student's t over the independent runs (the spread of
  their time averages), so it holds however long each run's correlation is.
* Seeds: run r of class X at v km/h uses a seed drawn from ``SeedSequence([seed, X, v, r])``
  — reproducible, and independent across cells.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_all_start_methods, get_context
from pathlib import Path

import numpy as np
import numpy.typing as npt
import scipy.stats

from quarter_car_node import oracle
from quarter_car_node.integrator import simulate
from quarter_car_node.model import Output, frequency_response, modes
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParams
from road_profile_node import iso8608
from road_profile_node.road import RoadRealisation, RoadSpec

FloatArray = npt.NDArray[np.float64]

HARVEST_COLUMNS: tuple[str, ...] = (
    "class",
    "phi0",
    "speed_kmh",
    "reps",
    "length_m",
    "mean_w",
    "rms_w",
    "mean_ci95_w",
    "analytic_mean_w",
    "analytic_rms_w",
)
"""Columns of ``harvest.csv``, in order."""

DEFAULT_CLASSES: tuple[str, ...] = ("A", "B", "C", "D", "E")
DEFAULT_SPEEDS_KMH: tuple[float, ...] = (30.0, 50.0, 60.0, 100.0)
DEFAULT_REPS: int = 10
DEFAULT_LENGTH_M: float = 1000.0
DEFAULT_SEED: int = 1
DEFAULT_OUT_DIR: str = "results/harvest"
SAMPLES_PER_M: float = 100.0
"""Spatial sampling of the study's roads (1/m): the default of docs/model.md §1.9."""
CURVE_SPEEDS_KMH: tuple[float, ...] = tuple(float(v) for v in range(10, 121, 10))
"""Speeds of the power-against-speed curves (10 to 120 km/h in steps of 10, docs/model.md §3.5)."""
SPECTRUM_SPEEDS_KMH: tuple[float, ...] = (10.0, 60.0, 120.0)
"""Speeds of the spectrum-of-P figure (class C)."""
MAX_D_OMEGA_RAD_PER_M: float = 0.01
MAX_CELL_SAMPLES: int = 10_000_000
"""The most road samples one cell holds, reps × length × SAMPLES_PER_M (ten times the
default's). A cell keeps its roads, states and powers as float64 arrays of that many
samples (about ten of them): 10⁷ samples is under 1 GB; 100 km × 10 reps would be 8 GB."""
KMH: float = 1.0 / 3.6
"""One km/h in m/s."""


class HarvestStudyError(ValueError):
    """A bad option of the harvest study; the message names the value and what is allowed."""


# --------------------------------------------------------------------------- options


def parse_classes(value: str | Sequence[str]) -> tuple[str, ...]:
    """ISO 8608 class letters from ``"A,B,C"`` or a sequence, upper-cased, in order given.

    Raises:
        HarvestStudyError: for an empty list, an unknown letter or a repeated one.
    """
    items = value.split(",") if isinstance(value, str) else list(value)
    letters = [str(x).strip().upper() for x in items if str(x).strip()]
    if not letters:
        raise HarvestStudyError(f"give at least one road class, got {value!r}")
    for letter in letters:
        if letter not in iso8608.ROAD_CLASS_PHI0:
            raise HarvestStudyError(
                f"unknown road class {letter!r}: allowed are {', '.join(iso8608.CLASS_LETTERS)}"
            )
    if len(set(letters)) != len(letters):
        raise HarvestStudyError(f"road classes must not repeat, got {','.join(letters)}")
    return tuple(letters)


def parse_speeds(value: str | Sequence[float]) -> tuple[float, ...]:
    """Speeds (km/h) from ``"30,50"`` or a sequence; each must be positive and finite.

    Raises:
        HarvestStudyError: for an empty list, a non-number or a non-positive speed.
    """
    items = value.split(",") if isinstance(value, str) else list(value)
    speeds: list[float] = []
    for item in items:
        text = str(item).strip()
        if not text:
            continue
        try:
            speed = float(text)
        except ValueError:
            raise HarvestStudyError(f"speed {text!r} is not a number (km/h)") from None
        if not (math.isfinite(speed) and speed > 0.0):
            raise HarvestStudyError(f"speed must be a positive finite number (km/h), got {text}")
        speeds.append(speed)
    if not speeds:
        raise HarvestStudyError(f"give at least one speed (km/h), got {value!r}")
    if len(set(speeds)) != len(speeds):
        raise HarvestStudyError(f"speeds must not repeat, got {value!r}")
    return tuple(speeds)


def check_reps(value: int) -> int:
    """Number of runs per cell, an integer ≥ 1 (≥ 2 for a confidence interval).

    Raises:
        HarvestStudyError: if it is not a positive integer.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise HarvestStudyError(f"reps must be a positive integer, got {value!r}")
    return int(value)


def check_length(value: float) -> float:
    """Road length (m), positive and finite.

    Raises:
        HarvestStudyError: if it is not.
    """
    try:
        length = float(value)
    except (TypeError, ValueError):
        raise HarvestStudyError(f"length must be a number (m), got {value!r}") from None
    if not (math.isfinite(length) and length > 0.0):
        raise HarvestStudyError(f"length must be a positive finite number (m), got {value!r}")
    min_length = 64.0 / SAMPLES_PER_M
    if length < min_length:
        raise HarvestStudyError(f"length must be at least {min_length:g} m, got {value!r}")
    return length


# --------------------------------------------------------------------------- one cell


def settle_time_s(vehicle: VehicleParams = DEFAULT_VEHICLE) -> float:
    """Lead-in time (s): five time constants 1/|Re λ| of the slowest-decaying eigenvalue."""
    m = modes(vehicle)
    rate = min(-z.real for mode in (m.body, m.wheel) for z in mode.eigenvalues)
    return 5.0 / max(rate, 1e-3)


def study_road_spec(phi0: float, total_length_m: float) -> RoadSpec:
    """The study's road PSD: the default band, ΔΩ fine enough not to repeat.

    The band is docs/model.md §1.3, the repetition §1.4.
    """
    band = RoadSpec(phi0)
    width = band.omega_max - band.omega_min
    cells = math.ceil(width / min(MAX_D_OMEGA_RAD_PER_M, 2.0 * math.pi / total_length_m))
    return RoadSpec(phi0, d_omega=width / cells)  # a whole number of cells: step exact


def road_seed(seed: int, letter: str, speed_kmh: float, rep: int) -> int:
    """The seed of run ``rep`` of class ``letter`` at ``speed_kmh`` (see the module notes)."""
    key = [int(seed), iso8608.CLASS_LETTERS.index(letter), round(speed_kmh * 1000), int(rep)]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


@dataclass(frozen=True)
class CellRoads:
    """The roads of one class × speed cell, in time.

    Attributes:
        letter: Road class.
        spec: Road PSD.
        speed_mps: Speed (m/s).
        dt_s: Time step (s).
        roads: Road elevation (m) at t = 0, dt, ..., shape (reps, N), lead-in included.
        n_lead: Samples of lead-in at the start of each road.
    """

    letter: str
    spec: RoadSpec
    speed_mps: float
    dt_s: float
    roads: FloatArray
    n_lead: int


def cell_roads(
    letter: str,
    speed_kmh: float,
    reps: int,
    length_m: float,
    seed: int,
    vehicle: VehicleParams = DEFAULT_VEHICLE,
) -> CellRoads:
    """Generate the ``reps`` independent roads of one cell (lead-in, then ``length_m``)."""
    v = speed_kmh * KMH
    lead_m = settle_time_s(vehicle) * v
    n_lead = math.ceil(lead_m * SAMPLES_PER_M)
    n = n_lead + math.floor(length_m * SAMPLES_PER_M * (1.0 + 1e-12)) + 1
    total = n / SAMPLES_PER_M
    spec = study_road_spec(iso8608.phi0_for_class(letter), total)
    ds = 1.0 / SAMPLES_PER_M
    roads = np.stack(
        [
            RoadRealisation(spec, road_seed(seed, letter, speed_kmh, r)).elevation_uniform(
                0.0, ds, n
            )
            for r in range(reps)
        ]
    )
    return CellRoads(letter, spec, v, ds / v, roads, n_lead)


@dataclass(frozen=True)
class CellRuns:
    """Per-run statistics of the damper power over the measured part of each road.

    Attributes:
        mean_w: Time average of P per run (W).
        mean_square_w2: Time average of P² per run (W²).
    """

    mean_w: FloatArray
    mean_square_w2: FloatArray


def power_statistics(power_w: FloatArray, n_lead: int) -> CellRuns:
    """Per-run mean and mean square of P(t), shape (reps, N), after the lead-in."""
    measured = power_w[:, n_lead:]
    return CellRuns(measured.mean(axis=1), np.mean(measured**2, axis=1))


def simulate_cell(cell: CellRoads, vehicle: VehicleParams = DEFAULT_VEHICLE) -> CellRuns:
    """Drive the passive car over a cell's roads with the project's integrator."""
    result = simulate(vehicle, cell.roads, cell.dt_s)
    return power_statistics(result.damper_power_w, cell.n_lead)


def interpolation_bias(speed_kmh: float, vehicle: VehicleParams = DEFAULT_VEHICLE) -> float:
    """Relative change of the mean power from driving the road's samples as straight lines.

    A first-order hold at dt = 1/(100·v) passes a road sinusoid at ω with the factor
    sinc(ω·dt/2)² (its images lie far above wheel hop and barely move the car), so the mean
    power is lowered by ∫ (sinc⁴ − 1)·c·|jω·H_rel|²·S dω / E[P]; the oracle gives it.
    """
    v = speed_kmh * KMH
    dt = 1.0 / (SAMPLES_PER_M * v)
    spec = RoadSpec(1e-6)

    def h2(omega: FloatArray) -> FloatArray:
        h = frequency_response(vehicle, Output.DAMPER_VELOCITY, omega)
        out: FloatArray = np.abs(h) ** 2
        return out

    full = oracle.spectral_integral(vehicle, spec, v, h2)
    held = oracle.spectral_integral(
        vehicle, spec, v, lambda w: h2(w) * np.sinc(w * dt / (2 * math.pi)) ** 4
    )
    return held / full - 1.0


def ci95_half_width(per_run: FloatArray) -> float:
    """Half-width of the Student-t 95 % interval of the mean of independent runs (nan if 1)."""
    n = per_run.size
    if n < 2:
        return math.nan
    t = float(scipy.stats.t.ppf(0.975, n - 1))
    return t * float(np.std(per_run, ddof=1)) / math.sqrt(n)


@dataclass(frozen=True)
class HarvestRow:
    """One row of ``harvest.csv`` (units in the names: W, m, km/h, m³/rad)."""

    road_class: str
    phi0: float
    speed_kmh: float
    reps: int
    length_m: float
    mean_w: float
    rms_w: float
    mean_ci95_w: float
    analytic_mean_w: float
    analytic_rms_w: float
    per_run_mean_w: tuple[float, ...] = field(default=(), compare=False, repr=False)

    def values(self) -> tuple[str, ...]:
        """The CSV fields, in the order of :data:`HARVEST_COLUMNS`."""
        return (
            self.road_class,
            f"{self.phi0:.6g}",
            f"{self.speed_kmh:g}",
            str(self.reps),
            f"{self.length_m:g}",
            f"{self.mean_w:.6g}",
            f"{self.rms_w:.6g}",
            f"{self.mean_ci95_w:.6g}",
            f"{self.analytic_mean_w:.6g}",
            f"{self.analytic_rms_w:.6g}",
        )

    @property
    def inside_ci(self) -> bool:
        """True when the analytic mean lies inside the Monte-Carlo 95 % interval."""
        return abs(self.mean_w - self.analytic_mean_w) <= self.mean_ci95_w


def run_cell(
    letter: str,
    speed_kmh: float,
    reps: int,
    length_m: float,
    seed: int,
    vehicle: VehicleParams = DEFAULT_VEHICLE,
) -> HarvestRow:
    """Generate, simulate and summarise one class × speed cell, with its oracle values."""
    cell = cell_roads(letter, speed_kmh, reps, length_m, seed, vehicle)
    runs = simulate_cell(cell, vehicle)
    analytic = oracle.expected_damper_power_w(vehicle, cell.spec, cell.speed_mps)
    return HarvestRow(
        road_class=letter,
        phi0=cell.spec.phi0,
        speed_kmh=float(speed_kmh),
        reps=reps,
        length_m=float(length_m),
        mean_w=float(np.mean(runs.mean_w)),
        rms_w=math.sqrt(float(np.mean(runs.mean_square_w2))),
        mean_ci95_w=ci95_half_width(runs.mean_w),
        analytic_mean_w=analytic,
        analytic_rms_w=math.sqrt(3.0) * analytic,
        per_run_mean_w=tuple(float(x) for x in runs.mean_w),
    )


# --------------------------------------------------------------------------- progress


class Progress:
    """A plain progress bar on stderr (a line per step when stderr is not a terminal)."""

    def __init__(self, total: int, label: str, enabled: bool = True, width: int = 30) -> None:
        self.total = max(total, 1)
        self.label = label
        self.enabled = enabled
        self.width = width
        self.done = 0
        self.start = time.perf_counter()
        self._tty = sys.stderr.isatty()

    def step(self, what: str = "") -> None:
        """Count one finished step."""
        self.done += 1
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if self._tty:
            filled = round(self.width * self.done / self.total)
            bar = "#" * filled + "." * (self.width - filled)
            end = "\n" if self.done >= self.total else ""
            sys.stderr.write(
                f"\r{self.label} [{bar}] {self.done}/{self.total} {elapsed:5.1f} s {what:<24}{end}"
            )
        else:
            sys.stderr.write(f"{self.label}: {self.done}/{self.total} ({elapsed:.1f} s) {what}\n")
        sys.stderr.flush()


# --------------------------------------------------------------------------- the study


@dataclass(frozen=True)
class HarvestResult:
    """What :func:`run_harvest_study` produced.

    Attributes:
        rows: One row per class × speed, classes outer, speeds inner.
        out_dir: The study directory.
        files: Paths of everything written.
        wall_time_s: Wall time of the whole study (s).
        notes: Named checks reported in ``harvest.md`` (PSD reverse check, P spectrum).
    """

    rows: tuple[HarvestRow, ...]
    out_dir: Path
    files: tuple[Path, ...]
    wall_time_s: float
    notes: dict[str, float]


def default_workers() -> int:
    """Worker processes for the sweep: the usable cores, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


def run_harvest_study(
    classes: str | Sequence[str] = DEFAULT_CLASSES,
    speeds_kmh: str | Sequence[float] = DEFAULT_SPEEDS_KMH,
    reps: int = DEFAULT_REPS,
    length_m: float = DEFAULT_LENGTH_M,
    seed: int = DEFAULT_SEED,
    out_dir: str | os.PathLike[str] = DEFAULT_OUT_DIR,
    progress: bool = True,
    vehicle: VehicleParams = DEFAULT_VEHICLE,
    workers: int | None = None,
    figures: bool = True,
) -> HarvestResult:
    """Run the harvest study and write its CSV, markdown table and figures.

    Args:
        classes: ISO 8608 classes, ``"A,B,C,D,E"`` or a sequence.
        speeds_kmh: Speeds (km/h), ``"30,50,60,100"`` or a sequence.
        reps: Independent roads per class × speed.
        length_m: Measured length of each road (m), after the lead-in.
        seed: Master seed.
        out_dir: Study directory (created).
        progress: Show a progress bar on stderr.
        vehicle: The quarter car.
        workers: Worker processes (default: usable cores, at most 4; 1 runs in-process).
        figures: Draw the PNG figures.

    Returns:
        The rows, the files written and the wall time.

    Raises:
        HarvestStudyError: for a bad option (the message names it).
    """
    start = time.perf_counter()
    letters = parse_classes(classes)
    speeds = parse_speeds(speeds_kmh)
    reps = check_reps(reps)
    length_m = check_length(length_m)
    if reps * length_m * SAMPLES_PER_M > MAX_CELL_SAMPLES:
        most_m = MAX_CELL_SAMPLES / SAMPLES_PER_M / reps
        raise HarvestStudyError(
            f"reps × length = {reps} × {length_m:g} m is {reps * length_m * SAMPLES_PER_M:.3g} "
            f"road samples per cell at {SAMPLES_PER_M:g} per metre; at most "
            f"{MAX_CELL_SAMPLES:.0e} fit in memory (a length up to {most_m:g} m)"
        )
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise HarvestStudyError(f"seed must be a non-negative integer, got {seed!r}")
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise HarvestStudyError(f"workers must be >= 1, got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    cells = [(letter, speed) for letter in letters for speed in speeds]
    bar = Progress(len(cells) + (1 if figures else 0), "harvest", progress)
    results: dict[tuple[str, float], HarvestRow] = {}
    args = [(letter, speed, reps, length_m, int(seed), vehicle) for letter, speed in cells]
    if n_workers == 1 or len(cells) == 1:
        for a in args:
            results[(a[0], a[1])] = run_cell(*a)
            bar.step(f"{a[0]} {a[1]:g} km/h")
    else:
        # fork where there is one: spawn would re-run the caller's __main__ in each worker.
        method = "fork" if "fork" in get_all_start_methods() else "spawn"
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=get_context(method)) as pool:
            futures = {pool.submit(run_cell, *a): (a[0], a[1]) for a in args}
            for future in as_completed(futures):
                key = futures[future]
                results[key] = future.result()
                bar.step(f"{key[0]} {key[1]:g} km/h")
    rows = tuple(results[c] for c in cells)

    files = [write_csv(out / "harvest.csv", rows)]
    notes: dict[str, float] = {}
    if figures:
        from regen_suspension.study import figures as figs

        drawn, notes = figs.draw_harvest_figures(out, rows, vehicle, int(seed), length_m)
        files.extend(drawn)
        bar.step("figures")
    for speed in speeds:
        notes[f"interpolation_bias_{speed:g}"] = interpolation_bias(speed, vehicle)
    wall = time.perf_counter() - start
    files.insert(1, write_markdown(out / "harvest.md", rows, notes, wall, vehicle, int(seed)))
    return HarvestResult(rows, out, tuple(files), wall, notes)


def write_csv(path: Path, rows: Sequence[HarvestRow]) -> Path:
    """Write ``harvest.csv``."""
    lines = [",".join(HARVEST_COLUMNS)] + [",".join(r.values()) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def markdown_table(rows: Sequence[HarvestRow]) -> str:
    """The rows as a markdown table (with a column saying if the oracle is inside the CI)."""
    head = (
        "| class | Φ0 (m³/rad) | speed (km/h) | reps | length (m) | mean P (W) | RMS P (W) "
        "| 95 % CI ± (W) | analytic mean (W) | analytic RMS (W) | oracle in CI |"
    )
    sep = "|" + "---|" * 11
    body = []
    for r in rows:
        inside = "n/a" if math.isnan(r.mean_ci95_w) else ("yes" if r.inside_ci else "no")
        body.append(
            f"| {r.road_class} | {r.phi0:.3g} | {r.speed_kmh:g} | {r.reps} | {r.length_m:g} "
            f"| {r.mean_w:.4g} | {r.rms_w:.4g} | {r.mean_ci95_w:.3g} | {r.analytic_mean_w:.4g} "
            f"| {r.analytic_rms_w:.4g} | {inside} |"
        )
    return "\n".join([head, sep, *body])


def write_markdown(
    path: Path,
    rows: Sequence[HarvestRow],
    notes: dict[str, float],
    wall_time_s: float,
    vehicle: VehicleParams,
    seed: int,
) -> Path:
    """Write ``harvest.md``: the table, the method and the checks."""
    inside = [r.inside_ci for r in rows if not math.isnan(r.mean_ci95_w)]
    worst = max((abs(r.mean_w / r.analytic_mean_w - 1.0) for r in rows), default=math.nan)
    lines = [
        "# Harvest potential of the passive suspension",
        "",
        "Mean and RMS of the damper power P(t) = c1·(ẏ2 − ẏ1)² by ISO 8608 class and speed:",
        "time-domain Monte-Carlo (exact discretisation of the quarter car, piecewise-linear",
        "road) against the analytic oracle (spectral integral over the road band; RMS = √3·mean).",
        "",
        markdown_table(rows),
        "",
        f"The oracle lies inside the 95 % interval in {sum(inside)} of {len(inside)} cells "
        f"(about {0.95 * len(inside):.0f} expected); the largest relative deviation of a "
        f"Monte-Carlo mean from it is {100 * worst:.2f} %.",
        "",
        "## Method",
        "",
        f"- Vehicle: m1 = {vehicle.m1:g} kg, m2 = {vehicle.m2:g} kg, k1 = {vehicle.k1:g} N/m, "
        f"k2 = {vehicle.k2:g} N/m, c1 = {vehicle.c1:g} N·s/m, c2 = {vehicle.c2:g} N·s/m.",
        "- Road: sum of sinusoids with random phases, band 0.01-100 rad/m, w = 2, "
        f"{SAMPLES_PER_M:g} samples/m; ΔΩ = min(0.01, 2π/road length) so no run repeats itself.",
        f"- Each run starts at rest with a lead-in of {settle_time_s(vehicle):.2f} s (five time "
        "constants of the slowest mode), left out of the statistics; dt = 1/(100·v).",
        "- 95 % CI: Student t over the runs' time averages. Master seed "
        f"{seed}; run seeds from SeedSequence([seed, class, speed, run]).",
        "- A random-phase road has fixed amplitudes, so the run-to-run scatter of a run's "
        "time-averaged power is smaller than for a Gaussian road of the same PSD: the "
        "intervals are those of this road model.",
        "- Curves over 10-120 km/h and over Φ0 in the figures are the oracle; the markers are "
        "the Monte-Carlo means with their 95 % intervals.",
        "",
    ]
    biases = {k: v for k, v in notes.items() if k.startswith("interpolation_bias_")}
    if biases:
        worst_bias = min(biases.values())
        lines.pop()  # continue the method list
        lines += [
            "- Between its 1 cm samples the road is driven as a straight line (first-order "
            "hold), which passes a road sinusoid at ω with sinc²(ω·dt/2): the expected mean "
            f"power is lowered by {100 * -worst_bias:.3f} % at most (at "
            f"{min(biases, key=lambda k: biases[k]).rsplit('_', 1)[1]} km/h; oracle-computed), "
            "a bias small against the intervals but not zero.",
            "",
        ]
    if any(not k.startswith("interpolation_bias_") for k in notes):
        lines += ["## Checks", ""]
        if "psd_median_ratio" in notes:
            lines.append(
                f"- PSD reverse check of a generated class C road: median Welch/target ratio "
                f"{notes['psd_median_ratio']:.3f}, largest smoothed deviation "
                f"{notes['psd_max_log_deviation']:.3f} decades, fitted Φ0 = "
                f"{notes['psd_fitted_phi0']:.3g} m³/rad (class "
                f"{iso8608.classify_phi0(notes['psd_fitted_phi0'])})."
            )
        for kmh in SPECTRUM_SPEEDS_KMH:
            key = f"spectrum_{kmh:g}"
            if f"{key}_median_hz" in notes:
                lines.append(
                    f"- Spectrum of P at {kmh:g} km/h (class C): half of the fluctuation "
                    f"power below {notes[f'{key}_median_hz']:.1f} Hz, "
                    f"{100 * notes[f'{key}_below_100hz']:.2f} % below 100 Hz (oracle); the "
                    f"road band ends at {notes[f'{key}_band_top_hz']:.0f} Hz."
                )
        lines.append("")
    lines += [f"Wall time: {wall_time_s:.1f} s.", ""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


# --------------------------------------------------------------------------- command line


def _classes_arg(text: str) -> tuple[str, ...]:
    try:
        return parse_classes(text)
    except HarvestStudyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _speeds_arg(text: str) -> tuple[float, ...]:
    try:
        return parse_speeds(text)
    except HarvestStudyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _reps_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"reps must be a positive integer, got {text!r}"
        ) from None
    try:
        return check_reps(value)
    except HarvestStudyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _length_arg(text: str) -> float:
    try:
        return check_length(text)  # type: ignore[arg-type]
    except HarvestStudyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _seed_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, got {text!r}")
    return value


def add_harvest_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the harvest study's options to a (sub)parser."""
    parser.add_argument(
        "--classes",
        type=_classes_arg,
        default=DEFAULT_CLASSES,
        metavar="A,B,...",
        help="ISO 8608 road classes, comma-separated (default: A,B,C,D,E)",
    )
    parser.add_argument(
        "--speeds",
        type=_speeds_arg,
        default=DEFAULT_SPEEDS_KMH,
        metavar="KMH,...",
        help="vehicle speeds in km/h, comma-separated (default: 30,50,60,100)",
    )
    parser.add_argument(
        "--reps",
        type=_reps_arg,
        default=DEFAULT_REPS,
        help=f"independent roads per class and speed (default: {DEFAULT_REPS})",
    )
    parser.add_argument(
        "--length",
        type=_length_arg,
        default=DEFAULT_LENGTH_M,
        metavar="M",
        help=f"measured length of each road in m (default: {DEFAULT_LENGTH_M:g})",
    )
    parser.add_argument(
        "--seed", type=_seed_arg, default=DEFAULT_SEED, help="master seed (default: 1)"
    )
    parser.add_argument(
        "--out",
        default=DEFAULT_OUT_DIR,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_OUT_DIR})",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: usable cores, at most 4)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-figures", action="store_true", help="CSV and markdown only")


def main_harvest(args: argparse.Namespace) -> int:
    """Run the study from parsed options; print the table; return the exit code."""
    try:
        result = run_harvest_study(
            classes=args.classes,
            speeds_kmh=args.speeds,
            reps=args.reps,
            length_m=args.length,
            seed=args.seed,
            out_dir=args.out,
            progress=not getattr(args, "no_progress", False),
            workers=getattr(args, "workers", None),
            figures=not getattr(args, "no_figures", False),
        )
    except HarvestStudyError as exc:
        print(f"study harvest: error: {exc}", file=sys.stderr)
        return 2
    print(markdown_table(result.rows))
    print(f"\nwrote {len(result.files)} files to {result.out_dir} in {result.wall_time_s:.1f} s")
    return 0
