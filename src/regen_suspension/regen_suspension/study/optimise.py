"""``study optimise --spec FILE.yaml --out DIR``: multi-objective design optimisation.

Optuna searches the spec's parameter space for designs that, over the road and speed mix,

* **maximise** the net harvested power (mix-weighted mean into the battery, W),
* **minimise** the ISO 2631-1 W_k-weighted RMS body acceleration (m/s²),
* **minimise** the RMS dynamic tyre load over the static load,

under the constraint that the peak suspension travel stays at or below
``constraints: {travel_peak_max_m: ...}``. Each trial is a design: its cells (every road
of the mix × every seed, as in a sweep) run on the engine, ``batch`` trials at a time, and
the trial's values are the design's figures over the mix
(:func:`regen_suspension.study.results.aggregate`). A trial with a failed cell is told
to Optuna as failed (its error recorded) and the optimisation goes on.

The spec, besides the keys every study has (:mod:`regen_suspension.study.spec`)::

    parameters:                      # the search space
      boost_converter_node.machine_constant_n_per_a: {low: 10.0, high: 80.0}
      quarter_car_node.mechanical_damping: {low: 0.0, high: 1500.0}
      quarter_car_node.k1: {low: 15000.0, high: 30000.0, scale: log}
      boost_converter_node.battery_open_circuit_voltage_v: [12.0, 48.0]  # a choice
    constraints: {travel_peak_max_m: 0.1}
    trials: 48                       # designs to evaluate
    batch: 8                         # trials evaluated at once (all their cells in parallel)
    sampler: {method: nsga2, seed: 1, population: 8}   # nsga2, tpe or random

The sampler is seeded and the trials are told in order batch by batch, so the same spec
asks for the same designs: a re-run replays them from the journal and goes on where a
killed run stopped. Files in ``--out``: ``trials.parquet``/``.csv`` (every trial),
``pareto.parquet``/``.csv`` (the feasible Pareto front), ``pareto.png`` (harvest against
comfort, coloured by road holding), ``designs/*.yaml`` (the chosen designs, as ROS 2
params files for ``simulate --params-file``: the design with the most power, the best
comfort, the best road holding, and the balanced one nearest the front's ideal point),
``cells.parquet``/``.csv``, ``summary.md``, ``study.json`` and the journal ``cells.jsonl``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from regen_suspension.params import write_params_file
from regen_suspension.study.cells import RunStats, compute, engine_lines
from regen_suspension.study.cells import write_study_json as _write_json
from regen_suspension.study.design_figures import harvest_vs_comfort
from regen_suspension.study.engine import Engine, LazyEngine
from regen_suspension.study.evaluate import METRICS, STATUS_OK
from regen_suspension.study.progress import Progress
from regen_suspension.study.report import md_table
from regen_suspension.study.results import (
    DESIGN_METRICS,
    Journal,
    aggregate,
    cell_columns,
    cell_row,
    versions,
    write_rows,
)
from regen_suspension.study.spec import (
    COMMON_KEYS,
    MAX_CELLS,
    Cell,
    Design,
    Range,
    Runs,
    SpecError,
    Value,
    allowed,
    coerce,
    distinct,
    nest,
    parse_range,
    parse_spec,
)
from regen_suspension.study.sweep import failed_lines, mix_lines, run_command

OPTIMISE_KEYS: tuple[str, ...] = (
    *COMMON_KEYS,
    "parameters",
    "constraints",
    "trials",
    "batch",
    "sampler",
)
SAMPLERS: tuple[str, ...] = ("nsga2", "tpe", "random")
OBJECTIVES: tuple[tuple[str, str], ...] = (
    ("net_power_w", "maximize"),
    ("aw_rms_mps2", "minimize"),
    ("tyre_load_rms_rel", "minimize"),
)
"""(design figure, direction) of each objective, in Optuna's order."""
CONSTRAINT = "travel_peak_excess_m"
"""The trials' constraint: peak travel − the limit (m), feasible at ≤ 0."""
CHOSEN: tuple[str, ...] = ("best_harvest", "best_comfort", "best_road_holding", "balanced")
"""The chosen designs of the front, each written as a params file."""


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class Dimension:
    """One parameter of the search space: a range, or a choice among values."""

    name: str
    range: Range | None = None
    choices: tuple[Value, ...] = ()

    def suggest(self, trial: Any) -> Value:
        """The trial's value of this parameter (checked against its declaration)."""
        r = self.range
        if r is None:
            value: Any = trial.suggest_categorical(self.name, list(self.choices))
        elif r.integer:
            value = trial.suggest_int(self.name, int(r.low), int(r.high), log=r.log)
        else:
            value = trial.suggest_float(self.name, r.low, r.high, log=r.log)
        return coerce(self.name, value)


@dataclass(frozen=True)
class OptimiseSpec:
    """An optimisation.

    Attributes:
        path: The spec file.
        text: Its text (kept in the results' metadata).
        runs: The mix, seeds, time and fixed parameters every trial runs on.
        dimensions: The search space.
        travel_peak_max_m: Largest allowed peak suspension travel (m).
        trials: Trials to evaluate.
        batch: Trials evaluated at once.
        sampler: ``nsga2``, ``tpe`` or ``random``.
        seed: The sampler's seed.
        population: NSGA-II's population size.
    """

    path: str
    text: str
    runs: Runs
    dimensions: tuple[Dimension, ...]
    travel_peak_max_m: float
    trials: int
    batch: int
    sampler: str
    seed: int
    population: int

    @property
    def varied(self) -> tuple[str, ...]:
        """The searched parameters, in the spec's order."""
        return tuple(d.name for d in self.dimensions)

    def make_sampler(self) -> Any:
        """The seeded Optuna sampler (it reads the trials' travel constraint)."""
        import optuna

        if self.sampler == "nsga2":
            return optuna.samplers.NSGAIISampler(population_size=self.population, seed=self.seed)
        if self.sampler == "tpe":
            return optuna.samplers.TPESampler(seed=self.seed)
        return optuna.samplers.RandomSampler(seed=self.seed)


def _dimension(name: str, entry: Any) -> Dimension:
    if isinstance(entry, list):
        choices = distinct(name, tuple(coerce(name, v) for v in entry), "parameters")
        return Dimension(name, choices=choices)
    if isinstance(entry, Mapping):
        return Dimension(name, range=parse_range(name, entry, "parameters"))
    raise SpecError(
        f"parameters: {name} must be {{low, high}} or a list of choices (allowed {allowed(name)})"
    )


def _count(doc: Mapping[str, Any], key: str, default: int, low: int) -> int:
    value = doc.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise SpecError(f"{key} = {value!r} must be an integer >= {low}")
    return value


def load_optimise(path: str | Path) -> OptimiseSpec:
    """Read and check an optimisation spec (nothing runs).

    Raises:
        SpecError: the first thing wrong with it, in one line.
    """
    p = parse_spec(path, OPTIMISE_KEYS, "{low, high} or a list of choices")
    doc, runs = p.doc, p.runs
    if not p.entries:
        raise SpecError("parameters is empty: give at least one NODE.PARAM to search")
    dims = tuple(_dimension(n, e) for n, e in p.entries.items())
    cons = doc.get("constraints")
    if not isinstance(cons, Mapping) or "travel_peak_max_m" not in cons:
        raise SpecError("constraints: give travel_peak_max_m, the largest peak travel (m)")
    if set(cons) - {"travel_peak_max_m"}:
        raise SpecError(
            f"constraints: unknown key {sorted(set(cons) - {'travel_peak_max_m'})[0]!r}; "
            "allowed is travel_peak_max_m"
        )
    limit = cons["travel_peak_max_m"]
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not limit > 0.0:
        raise SpecError(f"constraints: travel_peak_max_m = {limit!r} must be > 0 m")
    trials = _count(doc, "trials", 24, 1)
    cells = trials * len(runs.mix) * runs.seeds
    if cells > MAX_CELLS:
        raise SpecError(
            f"{trials} trials × {len(runs.mix)} road(s) × {runs.seeds} seed(s) = {cells} cells; "
            f"at most {MAX_CELLS} in one study"
        )
    sampler = doc.get("sampler") or {}
    if not isinstance(sampler, Mapping) or set(sampler) - {"method", "seed", "population"}:
        raise SpecError("sampler must be a mapping with keys method, seed, population")
    method = sampler.get("method", "nsga2")
    if method not in SAMPLERS:
        raise SpecError(f"sampler: method = {method!r}: allowed are {', '.join(SAMPLERS)}")
    seed = _count(sampler, "seed", 1, 0)
    population = _count(sampler, "population", 8, 2)
    batch = _count(doc, "batch", population, 1)
    return OptimiseSpec(
        str(path), p.text, runs, dims, float(limit), trials, batch, method, seed, population
    )


# --------------------------------------------------------------------------- the front


@dataclass
class TrialRecord:
    """One evaluated trial: its design, its cells and its figures.

    Attributes:
        number: Optuna's trial number.
        design: The trial's parameters.
        cells: Its cells.
        status: ``ok`` or ``failed``.
        error: The first failed cell's error.
        metrics: The design's figures over the mix.
        feasible: Within the travel constraint.
        pareto: On the feasible Pareto front.
    """

    number: int
    design: Design
    cells: list[Cell]
    status: str
    error: str
    metrics: dict[str, float]
    feasible: bool = False
    pareto: bool = False

    def row(self) -> dict[str, Any]:
        """The trial's row."""
        return {
            "trial": self.number,
            "design_id": self.cells[0].design_id,
            **dict(self.design),
            "status": self.status,
            "error": self.error,
            "feasible": self.feasible,
            "pareto": self.pareto,
            **self.metrics,
        }


def _objectives(r: TrialRecord) -> tuple[float, ...]:
    """The objectives as minimised quantities (the power negated)."""
    return tuple(
        -r.metrics[k] if direction == "maximize" else r.metrics[k] for k, direction in OBJECTIVES
    )


def pareto_front(records: Sequence[TrialRecord]) -> list[TrialRecord]:
    """The feasible designs no other feasible design dominates (in trial order).

    A design the sampler proposed twice is on it once, as its first trial.
    """
    seen: set[str] = set()
    pool = []
    for r in records:
        if r.feasible and r.cells[0].design_id not in seen:
            seen.add(r.cells[0].design_id)
            pool.append(r)
    out = []
    for r in pool:
        a = _objectives(r)
        dominated = False
        for s in pool:
            b = _objectives(s)
            if all(y <= x for x, y in zip(a, b, strict=True)) and b != a:
                dominated = True
                break
        if not dominated:
            out.append(r)
    return out


def choose(front: Sequence[TrialRecord]) -> dict[str, TrialRecord]:
    """The chosen designs of :data:`CHOSEN` (empty for an empty front).

    ``balanced`` is the design nearest the ideal point once each objective is scaled to
    [0, 1] over the front.
    """
    if not front:
        return {}
    objs = [_objectives(r) for r in front]
    lo = [min(o[i] for o in objs) for i in range(len(OBJECTIVES))]
    hi = [max(o[i] for o in objs) for i in range(len(OBJECTIVES))]

    def distance(o: tuple[float, ...]) -> float:
        return math.sqrt(
            sum(
                ((x - a) / (b - a) if b > a else 0.0) ** 2
                for x, a, b in zip(o, lo, hi, strict=True)
            )
        )

    def best(i: int) -> int:
        return min(range(len(front)), key=lambda j: (objs[j][i], j))

    picks = [best(i) for i in range(len(OBJECTIVES))]
    balanced = min(range(len(front)), key=lambda j: (distance(objs[j]), j))
    picks.append(balanced)
    return {name: front[j] for name, j in zip(CHOSEN, picks, strict=True)}


def write_design_file(path: Path, spec: OptimiseSpec, record: TrialRecord, name: str) -> Path:
    """A chosen design as a ROS 2 params file: the fixed and the searched parameters only."""
    flat: dict[str, Value] = {**dict(spec.runs.fixed), **dict(record.design)}
    m = record.metrics
    header = (
        f"{name}: trial {record.number} of study optimise --spec {Path(spec.path).name}.\n"
        f"Over its mix: net power {m['net_power_w']:.3f} W, a_w RMS "
        f"{m['aw_rms_mps2']:.3f} m/s², tyre load RMS {m['tyre_load_rms_rel']:.3f} of static, "
        f"travel peak {1e3 * m['travel_peak_m']:.1f} mm.\n"
        f"  simulate --params-file {path.name}"
    )
    return write_params_file(path, nest(flat), header=header)


# --------------------------------------------------------------------------- the study


@dataclass(frozen=True)
class OptimiseResult:
    """What :func:`run_optimise` produced.

    Attributes:
        spec: The optimisation.
        out_dir: The study directory.
        records: Every trial, in order.
        front: The feasible Pareto front.
        chosen: {name: trial} of :data:`CHOSEN`.
        stats: What this invocation computed.
        reused: Cells taken from the journal.
        files: Everything written.
    """

    spec: OptimiseSpec
    out_dir: Path
    records: list[TrialRecord]
    front: list[TrialRecord]
    chosen: dict[str, TrialRecord]
    stats: RunStats
    reused: int
    files: tuple[Path, ...]


def run_optimise(
    spec: OptimiseSpec | str | Path,
    out_dir: str | Path,
    engine: Engine | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    fresh: bool = False,
    echo: bool = True,
) -> OptimiseResult:
    """Run an optimisation (resuming from ``out_dir``'s journal) and write its files.

    Args: as :func:`regen_suspension.study.sweep.run_sweep`.

    Raises:
        SpecError: a bad spec (before any work).
        JournalError: ``out_dir`` holds the journal of other code or another study.
        EngineError: the engine did not start.
    """
    import optuna
    from optuna.trial import TrialState

    sp = spec if isinstance(spec, OptimiseSpec) else load_optimise(spec)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    journal = Journal(out / "cells.jsonl", "optimise", fresh=fresh)
    before = set(journal.done)
    stats = RunStats()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    directions: list[Any] = [d for _, d in OBJECTIVES]
    study = optuna.create_study(directions=directions, sampler=sp.make_sampler())
    per_trial = len(sp.runs.mix) * sp.runs.seeds
    if echo:
        print(
            f"optimise: {sp.trials} trials ({sp.sampler}, batches of {sp.batch}) × "
            f"{len(sp.runs.mix)} road(s) × {sp.runs.seeds} seed(s) = up to "
            f"{sp.trials * per_trial} cells of {sp.runs.duration_s:g} s",
            file=sys.stderr,
        )
    bar = Progress(sp.trials * per_trial, "optimise", progress, unit="cells")
    records: list[TrialRecord] = []
    try:
        with LazyEngine(engine, scheduler, workers) as lazy:
            while len(records) < sp.trials:
                asked = [study.ask() for _ in range(min(sp.batch, sp.trials - len(records)))]
                designs = [tuple((d.name, d.suggest(t)) for d in sp.dimensions) for t in asked]
                cells = [sp.runs.cells(g, t.number) for t, g in zip(asked, designs, strict=True)]
                flat = [c for cs in cells for c in cs]
                bar.drop(sum(c.cell_id in journal.done for c in flat))
                compute(flat, journal, lazy, stats, "optimise", progress, bar)
                for trial, design, cs in zip(asked, designs, cells, strict=True):
                    fig = aggregate(cs, journal.done)
                    rec = TrialRecord(trial.number, design, cs, fig.status, fig.error, fig.metrics)
                    if fig.status != STATUS_OK:
                        trial.set_user_attr("error", fig.error)
                        study.tell(trial, state=TrialState.FAIL)
                    else:
                        excess = fig.metrics["travel_peak_m"] - sp.travel_peak_max_m
                        rec.feasible = excess <= 0.0
                        trial.set_constraint(CONSTRAINT, excess)
                        study.tell(trial, [fig.metrics[k] for k, _ in OBJECTIVES])
                    records.append(rec)
    finally:
        journal.close()
    front = pareto_front(records)
    for r in front:
        r.pareto = True
    chosen = choose(front)
    reused = len({c.cell_id for r in records for c in r.cells} & before)
    files = _write(sp, out, records, front, chosen, journal, stats, reused)
    return OptimiseResult(sp, out, records, front, chosen, stats, reused, files)


def _write(
    sp: OptimiseSpec,
    out: Path,
    records: list[TrialRecord],
    front: list[TrialRecord],
    chosen: dict[str, TrialRecord],
    journal: Journal,
    stats: RunStats,
    reused: int,
) -> tuple[Path, ...]:
    varied = sp.varied
    meta = {
        "study": "optimise",
        "spec": sp.text,
        "spec_path": sp.path,
        "versions": versions(),
        "runs": sp.runs.as_dict(),
        "varied": list(varied),
        "objectives": [list(o) for o in OBJECTIVES],
        "travel_peak_max_m": sp.travel_peak_max_m,
    }
    columns = (
        "trial",
        "design_id",
        *varied,
        "status",
        "error",
        "feasible",
        "pareto",
        *DESIGN_METRICS,
    )
    files: list[Path] = []
    files += write_rows(out / "trials", columns, [r.row() for r in records], meta)
    front_rows = sorted((r.row() for r in front), key=lambda r: -r["net_power_w"])
    files += write_rows(out / "pareto", columns, front_rows, meta)
    cells = [c for r in records for c in r.cells]
    cell_rows = [cell_row(c, journal.done[c.cell_id]) for c in cells]
    files += write_rows(out / "cells", cell_columns(varied, METRICS), cell_rows, meta)
    feasible = [r.row() for r in records if r.feasible]
    infeasible = [r.row() for r in records if r.status == STATUS_OK and not r.feasible]
    files.append(
        harvest_vs_comfort(
            out / "pareto.png",
            feasible,
            f"Optimisation {Path(sp.path).name}: {len(records)} trials, {len(front)} on the front",
            front=front_rows,
            chosen=_labels(chosen),
            others=infeasible,
        )
    )
    designs = out / "designs"
    for old in designs.glob("*.yaml") if designs.exists() else ():
        old.unlink()
    for name, rec in chosen.items():
        files.append(write_design_file(designs / f"{name}.yaml", sp, rec, name))
    counts = {
        "trials": len(records),
        "failed_trials": sum(r.status != STATUS_OK for r in records),
        "feasible_trials": len(feasible),
        "front": len(front),
        "cells": len(cells),
        "computed_now": stats.computed,
        "reused": reused,
        "wall_s": stats.wall_s,
    }
    chosen_trials = {k: v.number for k, v in chosen.items()}
    files.append(
        _write_json(out / "study.json", {**meta, "counts": counts, "chosen": chosen_trials})
    )
    files.append(
        write_summary(
            out / "summary.md", sp, records, front_rows, chosen, cell_rows, stats, reused
        )
    )
    return tuple(files)


def _labels(chosen: Mapping[str, TrialRecord]) -> dict[str, dict[str, Any]]:
    """{"best_harvest, balanced": row}: one label per chosen trial."""
    names: dict[int, list[str]] = {}
    rows: dict[int, dict[str, Any]] = {}
    for name, rec in chosen.items():
        names.setdefault(rec.number, []).append(name)
        rows[rec.number] = rec.row()
    return {", ".join(names[n]): rows[n] for n in names}


def chosen_table(chosen: Mapping[str, TrialRecord]) -> str:
    """The chosen designs and their files, as a markdown table."""
    return md_table(
        ["file", "trial", "net power (W)", "a_w RMS (m/s²)", "tyre load RMS / static"],
        [
            [
                f"`designs/{k}.yaml`",
                r.number,
                f"{r.metrics['net_power_w']:.3f}",
                f"{r.metrics['aw_rms_mps2']:.3f}",
                f"{r.metrics['tyre_load_rms_rel']:.3f}",
            ]
            for k, r in chosen.items()
        ],
    )


def front_table(rows: Sequence[Mapping[str, Any]], varied: Sequence[str]) -> str:
    """The front (or any trials) as a markdown table."""
    columns = [
        "trial",
        *(v.partition(".")[2] for v in varied),
        "net power (W)",
        "a_w RMS (m/s²)",
        "tyre load RMS / static",
        "travel peak (mm)",
    ]
    body = [
        [
            r["trial"],
            *(f"{r[v]:.4g}" if isinstance(r[v], float) else r[v] for v in varied),
            f"{r['net_power_w']:.3f}",
            f"{r['aw_rms_mps2']:.3f}",
            f"{r['tyre_load_rms_rel']:.3f}",
            f"{1e3 * r['travel_peak_m']:.1f}",
        ]
        for r in rows
    ]
    return md_table(columns, body)


def write_summary(
    path: Path,
    sp: OptimiseSpec,
    records: Sequence[TrialRecord],
    front_rows: Sequence[Mapping[str, Any]],
    chosen: Mapping[str, TrialRecord],
    cell_rows: Sequence[dict[str, Any]],
    stats: RunStats,
    reused: int,
) -> Path:
    """``summary.md``: the search, the front, the chosen designs, the figure, the failures."""
    failed = sum(r.status != STATUS_OK for r in records)
    feasible = sum(r.feasible for r in records)
    lines = [
        f"# Design optimisation: {Path(sp.path).name}",
        "",
        f"- Objectives over the mix: maximise the net harvested power, minimise the W_k "
        f"RMS body acceleration and the RMS dynamic tyre load; peak travel at most "
        f"{1e3 * sp.travel_peak_max_m:g} mm.",
        f"- Search: {', '.join(f'`{v}`' for v in sp.varied)}; {len(records)} trials "
        f"({sp.sampler}, seed {sp.seed}, batches of {sp.batch}); {feasible} feasible, "
        f"{failed} failed, {len(front_rows)} on the Pareto front.",
        *engine_lines(stats, reused, len(cell_rows), sp.runs.duration_s),
        "",
        "## Roads and speeds",
        "",
        *mix_lines(sp.runs),
        "",
        "## Pareto front (feasible), by net power",
        "",
        front_table(front_rows, sp.varied) if front_rows else "No trial met the constraint.",
        "",
        "## Chosen designs",
        "",
    ]
    if chosen:
        lines += [
            "Each is a ROS 2 params file in `designs/` with the searched and fixed parameters "
            "only; run it through the graph with `simulate --params-file designs/NAME.yaml`.",
            "",
            chosen_table(chosen),
            "",
        ]
    else:
        lines += ["None: the front is empty.", ""]
    lines += ["## Figure", "", "![Pareto front](pareto.png)", ""]
    lines += failed_lines(cell_rows, sp.varied)
    lines += [
        "## Files",
        "",
        "`trials.parquet` / `.csv` (every trial), `pareto.parquet` / `.csv` (the front), "
        "`cells.parquet` / `.csv` (every cell), `designs/*.yaml`, `study.json`, and "
        "`cells.jsonl` (the journal a re-run resumes from).",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


# --------------------------------------------------------------------------- command line


def _report(result: OptimiseResult, wall_s: float) -> None:
    if result.chosen:
        print(chosen_table(result.chosen))
    else:
        print(
            f"study optimise: no trial kept the peak travel within "
            f"{1e3 * result.spec.travel_peak_max_m:g} mm; no design chosen",
            file=sys.stderr,
        )
    print(
        f"\n{len(result.records)} trials, {len(result.front)} on the front, "
        f"{len(result.chosen)} chosen design file(s) in {result.out_dir / 'designs'}; "
        f"{wall_s:.1f} s"
    )


def main_optimise(args: argparse.Namespace) -> int:
    """Run ``study optimise``; print the chosen designs; return the exit code."""
    return run_command("optimise", args, run_optimise, _report)
