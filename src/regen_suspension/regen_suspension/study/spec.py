"""Design-study specs: which node parameters vary, over which roads and speeds, seeds and time.

A spec is a YAML file read by ``study sweep`` and ``study optimise``. Parameters are named
by their node parameter names (``NODE.PARAM``, e.g. ``quarter_car_node.k1``), and every
value is checked against the node's own declaration (its type, its range, its choices:
the ``PARAMS`` table of the node package's ``config`` module) before any work starts. The
keys both studies share::

    duration_s: 60.0             # simulated time per cell (s)
    settle_s: 2.0                # start-up left out of the ride figures (s)
    seeds: {count: 2, base: 1}   # road realisations per road of the mix
    mix:                         # roads and speeds, weighted by share of driving time
      - {road_class: B, speed_kmh: 50, weight: 0.3}
      - {road_class: C, speed_kmh: 80, weight: 0.5}
      - {road_class: D, speed_kmh: 30, weight: 0.2}
    controller: {strategy: regen, preference: comfort}   # a value, or a list to vary
    fixed:                       # node parameters held for every design
      boost_converter_node.battery_open_circuit_voltage_v: 48.0

A sweep adds ``parameters`` (grid axes, crossed: a list of values, or
``{low, high, num, scale: linear|log}``) and an optional ``sample`` (a joint sample of
``n`` points over ranges ``{low, high, scale}``, by ``method`` ``sobol``, ``halton``,
``lhs`` or ``random`` from :mod:`scipy.stats.qmc`, crossed with the grid). An optimisation
adds ``parameters`` as its search space (ranges, or lists for a categorical choice),
``constraints: {travel_peak_max_m: ...}``, ``trials``, ``batch`` and ``sampler``
(:mod:`regen_suspension.study.optimise`).

Every design is run on every road of the mix with every seed: one *cell* is one run of
the pure closed loop. A cell's road seed is drawn from the road's own content (class,
speed, seed index and the spec's seed base), so every design drives the same roads
(common random numbers: differences between designs are not road scatter) and nothing
depends on the order the cells run in or the number of workers; ``seeds: {common_roads:
false}`` draws it from the design too. A cell's id is a hash of everything it runs, so a
re-run skips the cells it already has.

The road of a cell is the mix's, so the road node's ``road_class``, ``phi0``,
``speed_kmh``, ``seed``, ``duration``, speed profile and segments are the spec's to set,
not parameters.
"""

from __future__ import annotations

import hashlib
import importlib
import itertools
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from regen_graph.contract import NODE_NAMES
from regen_graph.parameters import ParamSpec
from regen_suspension.params import ParamsFileError, read_text_file
from road_profile_node.iso8608 import CLASS_LETTERS

Value = bool | int | float | str
"""A node parameter value a study may set (array parameters are not varied)."""
Design = tuple[tuple[str, Value], ...]
"""The parameters a design varies: (NODE.PARAM, value) in the spec's order."""

CELL_FORMAT = 1
"""Version of what a cell id covers; a change recomputes every cell."""

ROAD_OWNED: tuple[str, ...] = (
    "road_class",
    "phi0",
    "speed_kmh",
    "speed_profile_times",
    "speed_profile_kmh",
    "segment_starts",
    "segment_classes",
    "seed",
    "duration",
)
"""Road node parameters the spec's mix, seeds and duration set."""

CONTROLLER_KEYS: tuple[str, ...] = ("strategy", "preference")
"""The ``controller`` shorthand: ``harvest_controller.strategy`` and ``.preference``."""

MAX_CELLS = 1_000_000
"""The most cells one study may have. Building them takes about a minute and 1.3 GB in
the study's process (measured: 100,000 cells in 6 s, 130 MB), and at 0.25 s each they are
some 70 core-hours of 60 s cells; a larger question is several studies."""
MAX_CELL_DURATION_S = 3600.0
"""The longest simulated time of one cell (s): a worker holds its whole run, about 0.75 GB
for an hour (measured peak resident memory), so every worker of a machine can hold one."""

SAMPLE_METHODS: tuple[str, ...] = ("sobol", "halton", "lhs", "random")
SCALES: tuple[str, ...] = ("linear", "log")
COMMON_KEYS: tuple[str, ...] = ("duration_s", "settle_s", "seeds", "mix", "controller", "fixed")


class SpecError(ValueError):
    """A spec that cannot run; the one-line message names the key or parameter and the rule."""


# --------------------------------------------------------------------------- parameters


def node_parameter(qualified: str) -> ParamSpec:
    """The declaration of ``NODE.PARAM``, from the node package's ``config`` module.

    Raises:
        SpecError: an unknown node or parameter (the known ones are named).
    """
    node, dot, name = str(qualified).partition(".")
    if not dot or node not in NODE_NAMES:
        raise SpecError(
            f"unknown parameter {qualified!r}: name it NODE.PARAM with NODE one of "
            f"{', '.join(NODE_NAMES)}"
        )
    specs = {s.name: s for s in importlib.import_module(f"{node}.config").PARAMS}
    if name not in specs:
        raise SpecError(f"unknown parameter {qualified!r}: {node} has {', '.join(sorted(specs))}")
    return specs[name]


def _check_settable(qualified: str) -> ParamSpec:
    spec = node_parameter(qualified)
    node = qualified.partition(".")[0]
    if node == "road_profile_node" and spec.name in ROAD_OWNED:
        raise SpecError(
            f"{qualified} is set by the spec's mix, seeds and duration_s, not as a parameter"
        )
    if isinstance(spec.default, list):
        raise SpecError(f"{qualified} is an array parameter; a study sets single values only")
    return spec


def allowed(qualified: str) -> str:
    """The allowed values of ``NODE.PARAM``, as the node declares them."""
    return node_parameter(qualified).allowed()


def coerce(qualified: str, value: Any) -> Value:
    """``value`` as the parameter's type, checked against its declared range or choices.

    An integer given for a double parameter becomes a float (YAML reads 50 as an integer;
    a params file must carry 50.0).

    Raises:
        SpecError: a value of the wrong type or outside the declaration (named, with the
            allowed range).
    """
    spec = _check_settable(qualified)
    d = spec.default
    out: Value
    if isinstance(d, bool):
        if not isinstance(value, bool):
            raise SpecError(f"{qualified} = {value!r} is not true or false")
        out = value
    elif isinstance(d, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{qualified} = {value!r} is not an integer: allowed {spec.allowed()}")
        if isinstance(value, float) and not value.is_integer():
            raise SpecError(f"{qualified} = {value!r} is not an integer: allowed {spec.allowed()}")
        out = int(value)
    elif isinstance(d, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{qualified} = {value!r} is not a number: allowed {spec.allowed()}")
        out = float(value)
    else:
        if not isinstance(value, str):
            raise SpecError(f"{qualified} = {value!r} is not text: allowed {spec.allowed()}")
        out = value
    reason = spec.check(out)
    if reason is not None:
        raise SpecError(f"{qualified.partition('.')[0]}.{reason}")
    return out


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(f"{where} = {value!r} must be a finite number")
    return float(value)


def _integer(where: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise SpecError(f"{where} = {value!r} must be an integer >= {low}")
    return value


def _mapping(where: str, value: Any, keys: Sequence[str], required: Sequence[str] = ()) -> dict:
    if not isinstance(value, Mapping):
        raise SpecError(f"{where} must be a mapping with keys {', '.join(keys)}")
    unknown = sorted(set(map(str, value)) - set(keys))
    if unknown:
        raise SpecError(f"{where}: unknown key {unknown[0]!r}; allowed are {', '.join(keys)}")
    missing = [k for k in required if k not in value]
    if missing:
        raise SpecError(f"{where}: missing {missing[0]!r} (needs {', '.join(required)})")
    return dict(value)


# --------------------------------------------------------------------------- ranges and axes


@dataclass(frozen=True)
class Range:
    """A continuous (or integer) range of one parameter.

    Attributes:
        name: NODE.PARAM.
        low: Lower end, inclusive (the parameter's unit).
        high: Upper end, inclusive.
        log: Sample or space the values on a log scale.
        integer: The parameter is an integer.
    """

    name: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    def at(self, u: float) -> Value:
        """The value at ``u`` in [0, 1) of the range (integers: each one equally wide)."""
        if self.integer:
            lo, hi = int(self.low), int(self.high)
            return min(hi, lo + math.floor(u * (hi - lo + 1)))
        if self.log:
            return math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        return self.low + u * (self.high - self.low)


def parse_range(name: str, entry: Any, where: str) -> Range:
    """``{low, high, scale}`` of ``name``, both ends checked against the declaration.

    Raises:
        SpecError: a bad range or an end outside the parameter's declared range.
    """
    spec = _check_settable(name)
    m = _mapping(f"{where}: {name}", entry, ("low", "high", "scale"), ("low", "high"))
    if isinstance(spec.default, bool) or not isinstance(spec.default, (int, float)):
        raise SpecError(
            f"{where}: {name} is not a number ({spec.allowed()}): give a list of its values"
        )
    low, high = (coerce(name, m[k]) for k in ("low", "high"))
    assert isinstance(low, (int, float)) and isinstance(high, (int, float))
    if not low < high:
        raise SpecError(f"{where}: {name} needs low < high, got [{low!r}, {high!r}]")
    scale = m.get("scale", "linear")
    if scale not in SCALES:
        raise SpecError(f"{where}: {name} scale = {scale!r}: allowed are {', '.join(SCALES)}")
    if scale == "log" and low <= 0.0:
        raise SpecError(f"{where}: {name} on a log scale needs low > 0, got {low!r}")
    integer = isinstance(spec.default, int)
    return Range(name, float(low), float(high), scale == "log", integer)


@dataclass(frozen=True)
class Axis:
    """One varied parameter of a sweep and its values (the axes are crossed)."""

    name: str
    values: tuple[Value, ...]


def parse_axis(name: str, entry: Any, where: str = "parameters") -> Axis:
    """A list of values, or a grid ``{low, high, num, scale}``, of ``name``.

    Raises:
        SpecError: an empty or repeating list, a bad grid, a value outside the declaration.
    """
    if isinstance(entry, list):
        values = tuple(coerce(name, v) for v in entry)
    elif isinstance(entry, Mapping):
        grid = _mapping(f"{where}: {name}", entry, ("low", "high", "num", "scale"), ("num",))
        num = grid.pop("num")
        if isinstance(num, bool) or not isinstance(num, int) or not 0 <= num <= MAX_CELLS:
            raise SpecError(
                f"{where}: {name} num = {num!r} must be an integer in [1, {MAX_CELLS}]"
            )
        if num == 0:
            values = ()
        elif num == 1:
            values = (coerce(name, grid.get("low", grid.get("high"))),)
        else:
            r = parse_range(name, grid, where)
            space = np.geomspace if r.log else np.linspace
            raw = space(r.low, r.high, num)
            values = tuple(coerce(name, round(float(v)) if r.integer else float(v)) for v in raw)
    else:
        raise SpecError(
            f"{where}: {name} must be a list of values or {{low, high, num}} "
            f"(allowed {allowed(name)}); a single value goes under fixed"
        )
    return Axis(name, distinct(name, values, where))


def distinct(name: str, values: tuple[Value, ...], where: str) -> tuple[Value, ...]:
    """``values`` of ``name``, checked: at least one, none twice.

    Raises:
        SpecError: no value, or a value given twice.
    """
    if not values:
        raise SpecError(
            f"{where}: {name} is empty: give at least one value (allowed {allowed(name)})"
        )
    if len(set(values)) != len(values):
        raise SpecError(f"{where}: {name} repeats a value: {list(values)!r}")
    return values


@dataclass(frozen=True)
class Sample:
    """A joint sample of ``n`` points over ranges, by one of :data:`SAMPLE_METHODS`."""

    method: str
    n: int
    seed: int
    ranges: tuple[Range, ...]

    def points(self) -> list[dict[str, Value]]:
        """The ``n`` points, each {NODE.PARAM: value}, the same for the same spec."""
        from scipy.stats import qmc

        d = len(self.ranges)
        if self.method == "sobol":
            u = qmc.Sobol(d, scramble=True, rng=self.seed).random(self.n)
        elif self.method == "halton":
            u = qmc.Halton(d, scramble=True, rng=self.seed).random(self.n)
        elif self.method == "lhs":
            u = qmc.LatinHypercube(d, rng=self.seed).random(self.n)
        else:
            u = np.random.default_rng(self.seed).random((self.n, d))
        return [
            {r.name: coerce(r.name, r.at(float(x))) for r, x in zip(self.ranges, row, strict=True)}
            for row in u
        ]


def parse_sample(entry: Any) -> Sample:
    """The ``sample`` key of a sweep.

    Raises:
        SpecError: an unknown method, n < 1, a bad range, a Sobol' n that is not a power of 2.
    """
    m = _mapping("sample", entry, ("method", "n", "seed", "parameters"), ("n", "parameters"))
    method = m.get("method", "sobol")
    if method not in SAMPLE_METHODS:
        raise SpecError(f"sample: method = {method!r}: allowed are {', '.join(SAMPLE_METHODS)}")
    n = m["n"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SpecError(f"sample: n = {n!r} must be an integer >= 1 (the sweep is empty)")
    if n > MAX_CELLS:
        raise SpecError(f"sample: n = {n} is more than a study's {MAX_CELLS} cells")
    if method == "sobol" and n & (n - 1):
        lo = 1 << (n.bit_length() - 1)
        raise SpecError(
            f"sample: n = {n}: Sobol' points are balanced only in powers of 2 ({lo} or "
            f"{2 * lo}); method halton, lhs or random take any n"
        )
    seed = _integer("sample: seed", m.get("seed", 0), 0)
    params = m["parameters"]
    if not isinstance(params, Mapping) or not params:
        raise SpecError("sample: parameters must map at least one NODE.PARAM to {low, high}")
    ranges = tuple(parse_range(str(k), v, "sample") for k, v in params.items())
    return Sample(method, n, seed, ranges)


# --------------------------------------------------------------------------- runs and cells


@dataclass(frozen=True)
class MixEntry:
    """One road of the mix.

    Attributes:
        road_class: ISO 8608 class letter.
        speed_kmh: Constant speed (km/h).
        weight: Share of the driving time (the mix's weights normalised to sum 1).
    """

    road_class: str
    speed_kmh: float
    weight: float

    @property
    def label(self) -> str:
        """``C@80`` for class C at 80 km/h."""
        return f"{self.road_class}@{self.speed_kmh:g}"


def _digest(payload: Any) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def nest(flat: Mapping[str, Value]) -> dict[str, dict[str, Value]]:
    """{NODE.PARAM: value} as {node: {param: value}} (a params file's and the loop's layout)."""
    out: dict[str, dict[str, Value]] = {}
    for qualified, value in flat.items():
        node, _, name = qualified.partition(".")
        out.setdefault(node, {})[name] = value
    return out


@dataclass(frozen=True)
class Cell:
    """One run of the closed loop: a design on one road of the mix with one seed.

    Attributes:
        design_index: The design's place in the study.
        design: What the design varies, (NODE.PARAM, value).
        design_id: Hash of the design's parameters (varied and fixed).
        fixed: What every design holds, (NODE.PARAM, value).
        mix_index: The road's place in the mix.
        road_class: ISO 8608 class.
        speed_kmh: Speed (km/h).
        weight: The cell's share of its design's figures (mix weight / seeds).
        seed_index: Which realisation of the road.
        road_seed: The road's seed (from the cell's content).
        duration_s: Simulated time (s).
        settle_s: Start-up left out of the ride figures (s).
        cell_id: Hash of everything the cell runs.
    """

    design_index: int
    design: Design
    design_id: str
    fixed: Design
    mix_index: int
    road_class: str
    speed_kmh: float
    weight: float
    seed_index: int
    road_seed: int
    duration_s: float
    settle_s: float
    cell_id: str = field(default="", compare=False)

    def node_params(self) -> dict[str, dict[str, Value]]:
        """Every parameter the cell sets, {node: {param: value}} (for scenario_from_params)."""
        flat: dict[str, Value] = {**dict(self.fixed), **dict(self.design)}
        flat.update(
            {
                "road_profile_node.road_class": self.road_class,
                "road_profile_node.phi0": 0.0,
                "road_profile_node.speed_kmh": self.speed_kmh,
                "road_profile_node.seed": self.road_seed,
                "road_profile_node.duration": self.duration_s,
            }
        )
        return nest(flat)


@dataclass(frozen=True)
class Runs:
    """What every design of a study is run on: the mix, the seeds, the time, the fixed set.

    Attributes:
        mix: The roads and speeds, weights normalised.
        seeds: Realisations per road of the mix.
        seed_base: The study's seed (part of every road seed).
        common_roads: Every design drives the same roads (seeds from the road alone).
        duration_s: Simulated time per cell (s).
        settle_s: Start-up left out of the ride figures (s).
        fixed: Parameters every design holds, (NODE.PARAM, value).
    """

    mix: tuple[MixEntry, ...]
    seeds: int
    seed_base: int
    common_roads: bool
    duration_s: float
    settle_s: float
    fixed: Design

    def road_seed(self, entry: MixEntry, seed_index: int, design: Design) -> int:
        """The seed of one road realisation, from its content (see the module notes)."""
        payload: dict[str, Any] = {
            "base": self.seed_base,
            "road_class": entry.road_class,
            "speed_kmh": entry.speed_kmh,
            "seed_index": seed_index,
        }
        if not self.common_roads:
            payload["design"] = [list(p) for p in design]
        spec = node_parameter("road_profile_node.seed")
        assert spec.high is not None
        return int(_digest(payload)[:12], 16) % (int(spec.high) + 1)

    def design_id(self, design: Design) -> str:
        """Hash of a design's parameters, varied and fixed."""
        return _digest({"fixed": dict(self.fixed), "design": dict(design)})[:16]

    def cells(self, design: Design, design_index: int = 0) -> list[Cell]:
        """The cells of one design: every road of the mix × every seed."""
        did = self.design_id(design)
        out = []
        for mi, entry in enumerate(self.mix):
            for si in range(self.seeds):
                cell = Cell(
                    design_index=design_index,
                    design=design,
                    design_id=did,
                    fixed=self.fixed,
                    mix_index=mi,
                    road_class=entry.road_class,
                    speed_kmh=entry.speed_kmh,
                    weight=entry.weight / self.seeds,
                    seed_index=si,
                    road_seed=self.road_seed(entry, si, design),
                    duration_s=self.duration_s,
                    settle_s=self.settle_s,
                )
                cid = _digest(
                    {
                        "format": CELL_FORMAT,
                        "params": cell.node_params(),
                        "settle_s": cell.settle_s,
                    }
                )[:20]
                out.append(replace(cell, cell_id=cid))
        return out

    def as_dict(self) -> dict[str, Any]:
        """The runs as plain data (for the results' metadata)."""
        return {
            "mix": [vars(m) for m in self.mix],
            "seeds": self.seeds,
            "seed_base": self.seed_base,
            "common_roads": self.common_roads,
            "duration_s": self.duration_s,
            "settle_s": self.settle_s,
            "fixed": dict(self.fixed),
        }


def _parse_mix(entry: Any) -> tuple[MixEntry, ...]:
    if not isinstance(entry, list) or not entry:
        raise SpecError(
            "mix is empty: give at least one {road_class, speed_kmh, weight} (the sweep is empty)"
        )
    speed = node_parameter("road_profile_node.speed_kmh")
    raw = []
    for i, item in enumerate(entry):
        where = f"mix[{i}]"
        m = _mapping(
            where, item, ("road_class", "speed_kmh", "weight"), ("road_class", "speed_kmh")
        )
        letter = str(m["road_class"]).upper()
        if letter not in CLASS_LETTERS:
            raise SpecError(
                f"{where}: road_class = {m['road_class']!r}: allowed are "
                f"{', '.join(CLASS_LETTERS)}"
            )
        v = _number(f"{where}: speed_kmh", m["speed_kmh"])
        reason = speed.check(v)
        if reason is not None:
            raise SpecError(f"{where}: road_profile_node.{reason}")
        w = _number(f"{where}: weight", m.get("weight", 1.0))
        if w <= 0.0:
            raise SpecError(f"{where}: weight = {w!r} must be > 0 (a share of the driving time)")
        raw.append((letter, v, w))
    if len({(c, v) for c, v, _ in raw}) != len(raw):
        raise SpecError("mix: a road class and speed appear twice; merge their weights")
    total = sum(w for _, _, w in raw)
    return tuple(MixEntry(c, v, w / total) for c, v, w in raw)


def _controller(entry: Any) -> dict[str, Any]:
    m = _mapping("controller", entry, CONTROLLER_KEYS)
    return {f"harvest_controller.{k}": v for k, v in m.items()}


def parse_runs(doc: Mapping[str, Any]) -> tuple[Runs, dict[str, Any]]:
    """The shared keys of a spec: the runs, and the controller entries left to vary.

    Returns:
        The runs (scalar controller entries among its fixed parameters) and the
        controller entries given as lists ({NODE.PARAM: list}).

    Raises:
        SpecError: for any bad shared key.
    """
    from regen_suspension.closed_loop import ClosedLoopScenario

    block = ClosedLoopScenario(duration_s=MAX_CELL_DURATION_S).timing
    block_s = block.block_ns * 1e-9
    d = _number("duration_s", doc.get("duration_s", 60.0))
    if not block_s <= d <= MAX_CELL_DURATION_S:
        raise SpecError(
            f"duration_s = {d!r} is out of range: allowed [{block_s:g}, "
            f"{MAX_CELL_DURATION_S:g}] s per cell (at least one exchange block; a worker "
            "holds its whole run)"
        )
    settle = _number("settle_s", doc.get("settle_s", 2.0))
    if not 0.0 <= settle < d:
        raise SpecError(f"settle_s = {settle!r} must be in [0, duration_s = {d:g}) s")
    seeds = _mapping("seeds", doc.get("seeds", {}), ("count", "base", "common_roads"))
    count = seeds.get("count", 1)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise SpecError(f"seeds: count = {count!r} must be an integer >= 1 (the sweep is empty)")
    if count > MAX_CELLS:
        raise SpecError(f"seeds: count = {count} is more than a study's {MAX_CELLS} cells")
    base = _integer("seeds: base", seeds.get("base", 1), 0)
    common = seeds.get("common_roads", True)
    if not isinstance(common, bool):
        raise SpecError(f"seeds: common_roads = {common!r} must be true or false")
    mix = _parse_mix(doc.get("mix"))
    fixed_raw = doc.get("fixed") or {}
    if not isinstance(fixed_raw, Mapping):
        raise SpecError("fixed must map NODE.PARAM to a value")
    fixed: dict[str, Value] = {str(k): coerce(str(k), v) for k, v in fixed_raw.items()}
    varied: dict[str, Any] = {}
    for name, value in _controller(doc.get("controller") or {}).items():
        if name in fixed:
            raise SpecError(f"{name} is given both under controller and under fixed")
        if isinstance(value, list):
            varied[name] = value
        else:
            fixed[name] = coerce(name, value)
    runs = Runs(mix, count, base, common, d, settle, tuple(fixed.items()))
    return runs, varied


class _SpecLoader(yaml.SafeLoader):
    """The spec's YAML: YAML 1.2's floats, each key once.

    ``2e6`` and ``1e-3`` are numbers (YAML 1.1 reads them as text), and a key given twice
    in one mapping is refused (PyYAML would keep the last one silently).
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set[tuple[str, str]] = set()
        for key, _ in node.value:
            if not isinstance(key, yaml.ScalarNode) or key.value == "<<":
                continue
            if (key.tag, key.value) in seen:
                raise SpecError(
                    f"the spec gives {key.value!r} twice in one mapping (line "
                    f"{key.start_mark.line + 1}); give each key once"
                )
            seen.add((key.tag, key.value))
        return super().construct_mapping(node, deep=deep)


_SpecLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.VERBOSE,
    ),
    list("-+0123456789."),
)


def read_spec(path: str | Path, keys: Sequence[str]) -> tuple[dict[str, Any], str]:
    """A spec file's mapping and its text, its top-level keys checked against ``keys``.

    Raises:
        SpecError: a missing, unreadable, special or larger than 1 MiB file, bad YAML, a key
            given twice, an unknown top-level key.
    """
    p = Path(path)
    try:
        text = read_text_file(p, "the spec")
    except ParamsFileError as exc:
        raise SpecError(str(exc)) from None
    try:
        doc = yaml.load(text, Loader=_SpecLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1})" if mark is not None else ""
        raise SpecError(f"the spec {p} is not valid YAML{at}") from None
    if not isinstance(doc, Mapping):
        raise SpecError(f"the spec {p} must be a mapping of keys ({', '.join(keys)})")
    unknown = sorted(set(map(str, doc)) - set(keys))
    if unknown:
        raise SpecError(f"unknown key {unknown[0]!r} in the spec; allowed are {', '.join(keys)}")
    return dict(doc), text


# --------------------------------------------------------------------------- the sweep


SWEEP_KEYS: tuple[str, ...] = (*COMMON_KEYS, "parameters", "sample")


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: the grid axes crossed with the sample's points, each run on the runs.

    Attributes:
        path: The spec file.
        text: Its text (kept in the results' metadata).
        runs: The mix, seeds, time and fixed parameters.
        axes: The grid axes (lists and grids), crossed.
        sample: The joint sample, crossed with the grid, or None.
    """

    path: str
    text: str
    runs: Runs
    axes: tuple[Axis, ...]
    sample: Sample | None

    @property
    def varied(self) -> tuple[str, ...]:
        """The varied parameters, in the spec's order (grid axes, then the sample's)."""
        sampled = tuple(r.name for r in self.sample.ranges) if self.sample else ()
        return tuple(a.name for a in self.axes) + sampled

    def designs(self) -> list[Design]:
        """Every design: the product of the axes (the first varies slowest) × the sample."""
        grid = list(itertools.product(*(a.values for a in self.axes)))
        points = self.sample.points() if self.sample else [{}]
        names = [a.name for a in self.axes]
        return [
            (*zip(names, combo, strict=True), *point.items()) for combo in grid for point in points
        ]

    def cells(self) -> list[Cell]:
        """Every cell, designs outer, then the mix, then the seeds."""
        return [c for i, d in enumerate(self.designs()) for c in self.runs.cells(d, i)]


@dataclass(frozen=True)
class Parsed:
    """A spec file read: its mapping and text, its runs, its varied entries unparsed.

    Attributes:
        doc: The spec's mapping.
        text: Its text.
        runs: The mix, seeds, time and fixed parameters.
        entries: {NODE.PARAM: entry} of ``parameters`` and the listed controller keys.
    """

    doc: dict[str, Any]
    text: str
    runs: Runs
    entries: dict[str, Any]


def parse_spec(path: str | Path, keys: Sequence[str], shape: str) -> Parsed:
    """Read a spec, its shared keys and its ``parameters`` (each named once, none fixed).

    Args:
        path: The spec file.
        keys: Its allowed top-level keys.
        shape: What a ``parameters`` entry is, for the error of a bad ``parameters``.

    Raises:
        SpecError: for the first thing wrong.
    """
    doc, text = read_spec(path, keys)
    runs, entries = parse_runs(doc)
    params = doc.get("parameters") or {}
    if not isinstance(params, Mapping):
        raise SpecError(f"parameters must map NODE.PARAM to {shape}")
    for name, entry in params.items():
        if str(name) in entries:
            raise SpecError(f"{name} is given both under controller and under parameters")
        if str(name) in dict(runs.fixed):
            raise SpecError(f"{name} is both fixed and varied")
        entries[str(name)] = entry
    return Parsed(doc, text, runs, entries)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec (nothing runs).

    Raises:
        SpecError: the first thing wrong with it, in one line.
    """
    p = parse_spec(path, SWEEP_KEYS, "a list of values or {low, high, num}")
    doc, runs = p.doc, p.runs
    axes = tuple(parse_axis(name, entry) for name, entry in p.entries.items())
    sample = parse_sample(doc["sample"]) if doc.get("sample") is not None else None
    designs = math.prod(len(a.values) for a in axes) * (sample.n if sample else 1)
    cells = designs * len(runs.mix) * runs.seeds
    if cells > MAX_CELLS:
        raise SpecError(
            f"the sweep has {designs} designs × {len(runs.mix)} road(s) × {runs.seeds} seed(s) "
            f"= {cells} cells; at most {MAX_CELLS} in one study"
        )
    names = [a.name for a in axes] + ([r.name for r in sample.ranges] if sample else [])
    for name in names:
        if names.count(name) > 1:
            raise SpecError(f"{name} is varied twice (under parameters and sample)")
        if name in dict(runs.fixed):
            raise SpecError(f"{name} is both fixed and varied")
    return SweepSpec(str(path), p.text, runs, axes, sample)
