"""The README's results digest and graph tables, generated from what the commands wrote.

Every figure the README states in a generated block comes from a file a named command
writes (``docs/results/``) or from the code that owns the fact (the graph contract), so
the README cannot drift from them: ``study digest`` rewrites the blocks in place and
``study digest --check`` (and a test) fails when a block differs from what it would write.

A block sits between ``<!-- digest:NAME -->`` and ``<!-- /digest:NAME -->`` lines; the text
between them belongs to this module, the text around them to the README's authors.
"""

from __future__ import annotations

import csv
import json
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

_BLOCK = re.compile(
    r"(?P<open><!-- digest:(?P<name>[a-z_-]+) -->\n)(?P<body>.*?)"
    r"(?P<close><!-- /digest:(?P=name) -->)",
    re.DOTALL,
)


class DigestError(ValueError):
    """A results file the digest needs is missing or does not hold what it should."""


def _g(x: float, digits: int = 4) -> str:
    """``x`` to ``digits`` significant figures (whole numbers never in exponent form)."""
    return f"{x:.0f}" if abs(x) >= 10**digits else f"{x:.{digits}g}"


def _table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    """A markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
    except OSError as exc:
        raise DigestError(f"cannot read {path}: {exc.strerror or exc}") from None


def _one(rows: list[dict[str, str]], path: Path, **key: str) -> dict[str, str]:
    hits = [r for r in rows if all(r.get(k) == v for k, v in key.items())]
    if len(hits) != 1:
        raise DigestError(f"{path}: expected one row with {key}, found {len(hits)}")
    return hits[0]


def main_job(results: Path) -> str:
    """The default scenario's physics, from ``simulate --out docs/results/default``."""
    path = results / "default" / "summary.json"
    try:
        s = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DigestError(f"cannot read {path}: {exc}") from None
    harvest = results / "harvest" / "harvest.csv"
    oracle = float(
        _one(_rows(harvest), harvest, **{"class": "C", "speed_kmh": "60"})["analytic_mean_w"]
    )
    lines = _table(
        ("quantity", "value"),
        (
            (
                "simulated",
                f"{s['sim_time_s']:g} s, {s['blocks']} blocks, {s['state_samples']} samples",
            ),
            (
                "mean damper power",
                f"{s['mean_damper_power_w']:.3f} W (the oracle: {oracle:.2f} W)",
            ),
            ("RMS damper power", f"{s['rms_damper_power_w']:.3f} W"),
            ("mean machine power (mechanical)", f"{s['mean_actuator_power_w']:.3f} W"),
            ("mean harvested (into the battery)", f"{s['mean_harvested_power_w']:.3f} W"),
            ("battery energy", f"{s['battery_energy_j']:.1f} J"),
            ("final state of charge", f"{s['final_soc']:.5f}"),
            ("mode", f"{s['final_mode']} ({s['mode_changes']} changes)"),
            ("messages dropped / refused", f"{s['messages_dropped']} / {s['messages_refused']}"),
        ),
    )
    return "\n".join(lines) + "\n"


def harvest(results: Path) -> str:
    """Mean damper power by class and speed, Monte-Carlo (oracle), from ``study harvest``."""
    path = results / "harvest" / "harvest.csv"
    rows = _rows(path)
    speeds = sorted({int(r["speed_kmh"]) for r in rows})
    classes = sorted({r["class"] for r in rows})
    table = []
    inside = 0
    worst = 0.0
    for c in classes:
        cells = []
        for v in speeds:
            r = _one(rows, path, **{"class": c, "speed_kmh": str(v)})
            mean, oracle, ci = (float(r[k]) for k in ("mean_w", "analytic_mean_w", "mean_ci95_w"))
            inside += abs(mean - oracle) <= ci
            worst = max(worst, abs(mean - oracle) / oracle)
            cells.append(f"{_g(mean)} ({_g(oracle)})")
        table.append((c, *cells))
    out = _table(("class", *(f"{v} km/h" for v in speeds)), table)
    out.append("")
    out.append(
        f"Monte-Carlo mean in W (the analytic oracle in brackets); the oracle lies inside the "
        f"95 % interval in {inside} of {len(rows)} cells, the largest deviation is "
        f"{100 * worst:.2f} %."
    )
    return "\n".join(out) + "\n"


def circuits(results: Path) -> str:
    """The four reference circuits, from ``study circuits``."""
    path = results / "circuits" / "circuits.csv"
    keys = ("v_rect_v", "v_out_v", "load_power_w", "battery_power_w", "efficiency")
    header = ("circuit", "load", "v_rect (V)", "v_out (V)", "load power (W)", "battery power (W)")
    out = _table(
        (*header, "efficiency"),
        ((r["circuit"], r["load"], *(_g(float(r[k])) for k in keys)) for r in _rows(path)),
    )
    energy = results / "circuits" / "energy.csv"
    rows = _rows(energy)
    with_ = {r["quantity"]: float(r["with converter"]) for r in rows}
    without = {r["quantity"]: float(r["without converter"]) for r in rows}
    try:
        stored = (with_["energy stored"], without["energy stored"])
        into = (with_["mechanical power in"], without["mechanical power in"])
    except KeyError as exc:
        raise DigestError(f"{energy}: no row {exc}") from None
    out.append("")
    out.append(
        f"Energy account of the circuit study's class C run fed to the chain: with the boost "
        f"converter {into[0]:.0f} J in, {stored[0]:.0f} J stored "
        f"({100 * stored[0] / into[0]:.1f} %); "
        f"with the bridge straight on the battery {into[1]:.0f} J in, {stored[1]:.0f} J stored."
    )
    return "\n".join(out) + "\n"


CONTROL_CASES = (("C", "60"), ("D", "60"))
"""The cells of ``study control`` the README shows (the rest are in control.md)."""


def control(results: Path) -> str:
    """Energy against comfort for every strategy on classes C and D at 60 km/h."""
    path = results / "control" / "control.csv"
    rows = _rows(path)
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    table = []
    for cls, speed in CONTROL_CASES:
        for st in strategies:
            r = _one(rows, path, strategy=st, **{"class": cls, "speed_kmh": speed})
            table.append(
                (
                    f"{cls}, {speed} km/h",
                    st,
                    f"{float(r['net_energy_j_per_km']):.0f}",
                    f"{float(r['aw_rms_mps2']):.3f}",
                    f"{float(r['tyre_load_rms_rel']):.3f}",
                    f"{1e3 * float(r['travel_rms_m']):.1f} / "
                    f"{1e3 * float(r['travel_peak_m']):.1f}",
                )
            )
    header = ("class, speed", "strategy", "net energy (J/km)", "a_w RMS (m/s²)")
    out = _table((*header, "tyre load RMS / static", "travel RMS / peak (mm)"), table)
    return "\n".join(out) + "\n"


def sweep(results: Path) -> str:
    """The example design sweep's best designs, from ``study sweep``."""
    path = results / "sweep" / "designs.csv"
    rows = [r for r in _rows(path) if r.get("status") == "ok"]
    if not rows:
        raise DigestError(f"{path}: no design ran")
    varied = [k for k in rows[0] if "." in k]
    by_power = sorted(rows, key=lambda r: -float(r["net_power_w"]))[:3]
    by_comfort = min(rows, key=lambda r: float(r["aw_rms_mps2"]))
    table = []
    for why, r in [*(("net power", r) for r in by_power), ("comfort", by_comfort)]:
        table.append(
            (
                why,
                *(r[k] if r[k] in ("true", "false") else _g(float(r[k])) for k in varied),
                f"{float(r['net_power_w']):.1f}",
                f"{float(r['aw_rms_mps2']):.3f}",
                f"{float(r['tyre_load_rms_rel']):.3f}",
                f"{1e3 * float(r['travel_peak_m']):.1f}",
            )
        )
    names = (f"`{k.split('.', 1)[1]}`" for k in varied)
    tail = ("net power (W)", "a_w RMS (m/s²)", "tyre load RMS / static", "travel peak (mm)")
    out = _table(("best by", *names, *tail), table)
    out.append("")
    out.append(f"{len(rows)} designs, each on the spec's mix of roads and speeds.")
    return "\n".join(out) + "\n"


def _bench_core(rows: list[dict[str, str]]) -> list[str]:
    r = next((r for r in rows if r["case"].startswith("default scenario")), rows[0])
    cost = ""
    cell = next((c for c in rows if c["case"].startswith("study control cell")), None)
    match = re.search(r"\((\d+(?:\.\d+)?) s,", cell["case"]) if cell else None
    if cell is not None and match:  # what a study's cell costs: its time over the median RTF
        seconds = float(match.group(1)) / float(cell["compiled RTF"].split()[0])
        cost = f"; a {match.group(1)} s study cell {1e3 * seconds:.0f} ms of one core"
    return [
        f"closed loop without ROS, {r['case']}",
        f"{r['reference RTF']}× real time (pure-Python kernels)",
        f"{r['compiled RTF']}× (compiled kernels), {r['compiled us/block']} µs a block{cost}",
        f"{r['ratio']}×",
    ]


def _bench_graph(rows: list[dict[str, str]]) -> list[str]:
    by = {r["configuration"]: r for r in rows}
    ref = next(r for c, r in by.items() if c.startswith("reference"))
    graph = [f"{r['RTF']}× {c}" for c, r in by.items() if "lockstep" in c]
    rec = [f"{c} {r['RTF']}" for c, r in by.items() if c.startswith("recorded")]
    return [
        "the whole graph at 1 kHz, default scenario",
        f"{ref['RTF']}× (the same cores without ROS)",
        "; ".join(graph),
        "; ".join(rec) or "recorded / unrecorded -",
    ]


ONE_ROW_BENCHMARKS: Mapping[str, tuple[str, str, str, str]] = {
    "bag": (
        "writing the recorded stream",
        "{mcap Writer (us/msg)} µs/msg (mcap's Writer.add_message)",
        "{recorder (us/msg)} µs/msg (the recorder's writer; the floor, records packed by "
        "hand without indexes: {floor (us/msg)})",
        "{mcap Writer / recorder}×",
    ),
    "sweep": (
        "design study engine, {cells x duration} cells",
        "{1 worker (cells/s)} cells/s on 1 worker",
        "{2 workers (cells/s)} cells/s on 2 (overhead {overhead per cell} a cell)",
        "{2 / 1}×; 10⁴ cells on 64 cores ≈ {64-core projection (min)} min",
    ),
    "road": (
        "road generation, 10⁶ samples",
        "{direct sum (s)} s (direct sum)",
        "{chirp-z (s)} s (chirp-z)",
        "{speed-up}×",
    ),
    "integrator": (
        "harvest-study subset, {samples} samples",
        "{RK45 (s)} s (solve_ivp RK45)",
        "{exact (s)} s (exact discretisation)",
        "{speed-up}×",
    ),
}
"""Benchmarks whose run is one history row: the README's cells, by the row's columns."""


def _one_row(templates: tuple[str, ...]) -> Callable[[list[dict[str, str]]], list[str]]:
    def cells(rows: list[dict[str, str]]) -> list[str]:
        return [t.format_map(rows[0]) for t in templates]

    return cells


BENCHMARKS: Mapping[str, Callable[[list[dict[str, str]]], list[str]]] = {
    "core": _bench_core,
    "graph": _bench_graph,
    **{name: _one_row(t) for name, t in ONE_ROW_BENCHMARKS.items()},
}
"""The history's sections the README sums up, in its order."""


def benchmarks(results: Path) -> str:
    """The last run of each benchmark, from ``docs/results/benchmarks.md``."""
    from regen_suspension import bench_history

    path = results / "benchmarks.md"
    table = []
    for name, cells in BENCHMARKS.items():
        rows = bench_history.latest(path, name)
        if not rows:
            continue
        try:
            what = cells(rows)
        except (KeyError, StopIteration) as exc:
            raise DigestError(f"{path}: section {name} lacks {exc}") from None
        r = rows[0]
        table.append(
            (
                f"`benchmark {name}`",
                *what,
                f"{r['date (UTC)'][:10]}, {r['machine']}, load {r['load']}",
            )
        )
    if not table:
        raise DigestError(f"{path}: no benchmark has written to it")
    header = ("command", "what", "baseline", "the project", "ratio", "measured")
    return "\n".join(_table(header, table)) + "\n"


KEY_PARAMETERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "road_profile_node",
        (
            "road_class",
            "phi0",
            "speed_kmh",
            "segment_classes",
            "duration",
            "seed",
            "exchange_rate_hz",
            "time_mode",
        ),
    ),
    ("quarter_car_node", ("mechanical_damping",)),
    ("harvest_controller", ("strategy", "preference", "rough_on_phi0")),
    (
        "boost_converter_node",
        ("converter_enabled", "machine_constant_n_per_a", "battery_open_circuit_voltage_v"),
    ),
)
"""The parameters users reach for first (the full list: docs/parameters.md)."""


def parameters(results: Path) -> str:
    """The key parameters with their declared defaults and descriptions."""
    del results  # the declarations own these facts
    import importlib

    table = []
    for node, names in KEY_PARAMETERS:
        specs = {s.name: s for s in importlib.import_module(f"{node}.config").PARAMS}
        for name in names:
            if name not in specs:
                raise DigestError(f"{node} declares no parameter {name!r}")
            s = specs[name]
            default = "[]" if s.default == [] else s.default
            ro = " (read-only)" if s.read_only else ""
            table.append((node, f"`{name}`", default, s.description + ro))
    out = _table(("node", "parameter", "default", "what it does"), table)
    return "\n".join(out) + "\n"


def _qos_text(qos: Any) -> str:
    """A QoS profile as ``ros2 topic info -v`` words it, shortly."""
    depth = f", depth {qos.depth}" if qos.history.name == "KEEP_LAST" else ""
    return f"{qos.reliability.name.lower()}, {qos.durability.name.lower()}{depth}"


def topics(results: Path) -> str:
    """Every topic of the graph contract: type, publisher, subscribers, rate and QoS."""
    del results  # the contract owns these facts
    from regen_graph import graph

    table = []
    for t in graph.ALL_TOPICS:
        pkg = t.msg_type.__module__.partition(".msg")[0]
        table.append(
            (
                f"`{t.relative}`",
                f"`{pkg}/{t.msg_type.__name__}`",
                t.publisher,
                ", ".join(t.subscribers) or "viewers, bags",
                t.rate,
                _qos_text(t.qos),
            )
        )
    header = ("topic (relative)", "type", "publisher", "subscribers", "rate (defaults)", "QoS")
    return "\n".join(_table(header, table)) + "\n"


RENDERERS: Mapping[str, Callable[[Path], str]] = {
    "topics": topics,
    "main-job": main_job,
    "parameters": parameters,
    "harvest": harvest,
    "circuits": circuits,
    "control": control,
    "sweep": sweep,
    "benchmarks": benchmarks,
}
"""Every block the README may hold, by name."""


def update(
    text: str, results: Path, renderers: Mapping[str, Callable[[Path], str]] = RENDERERS
) -> str:
    """``text`` with every digest block regenerated from ``results``.

    Raises:
        DigestError: A block names no renderer, or a results file is missing or wrong.
    """

    def fill(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in renderers:
            raise DigestError(f"unknown digest block {name!r} (known: {', '.join(renderers)})")
        return m.group("open") + renderers[name](results) + m.group("close")

    return _BLOCK.sub(fill, text)


def blocks(text: str) -> list[str]:
    """The names of the digest blocks in ``text``, in order."""
    return [m.group("name") for m in _BLOCK.finditer(text)]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m regen_suspension.digest [--check] [--readme README.md]``."""
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m regen_suspension.digest",
        description="Regenerate the README's digest blocks from docs/results/ and the code "
        "(--check: only say whether they are current).",
    )
    p.add_argument("--readme", type=Path, default=Path("README.md"))
    p.add_argument("--results", type=Path, default=Path("docs/results"))
    p.add_argument("--check", action="store_true", help="exit 1 when a block is out of date")
    args = p.parse_args(argv)
    try:
        text = args.readme.read_text(encoding="utf-8")
        new = update(text, args.results)
    except OSError as exc:
        p.error(f"cannot read {args.readme}: {exc.strerror or exc}")
    except DigestError as exc:
        p.error(str(exc))
    if new == text:
        print(f"{args.readme}: {len(blocks(text))} digest blocks current")
        return 0
    if args.check:
        print(f"{args.readme}: digest blocks out of date; run python -m regen_suspension.digest")
        return 1
    args.readme.write_text(new, encoding="utf-8")
    print(f"{args.readme}: {len(blocks(new))} digest blocks rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
