"""Fuzz tier: any value for the nodes' parameters, any params file, any simulate command line.

* Every declared parameter, given any value of its declared type (rclpy enforces the
  type; nan, inf, extremes, empty and odd text included), one at a time and a few
  together, goes through the node's ``from_params``: the set is accepted and its
  configuration is usable, or refused with a ValueError that names a parameter given.
  This is the path of start and of every run-time change (the on-set callback).
* Any text or bytes as a params file: read, or refused with ParamsFileError; what is
  written is read back the same.
* Any command line from simulate's options with hostile values: prepared, or refused
  with a message (argparse's exit, ParamsFileError, SimulationError), never anything else.
"""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from regen_graph.contract import NODE_NAMES
from regen_graph.parameters import ParamSpec
from regen_suspension.params import (
    ParamsFileError,
    parse_params_text,
    read_params_file,
    write_params_file,
)

pytestmark = pytest.mark.fuzz

FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

MODULES = {node: importlib.import_module(f"{node}.config") for node in NODE_NAMES}

odd_floats = st.one_of(
    st.floats(),  # nan, ±inf, subnormals, ±1.8e308
    st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, 5e-324, 1.0, -1.0]),
    st.floats(-1e6, 1e6),
)
odd_text = st.one_of(st.text(max_size=12), st.sampled_from(["", " ", "C", "c", "nan", "Z"]))


def _values(spec: ParamSpec) -> st.SearchStrategy[Any]:
    """Any value of the parameter's declared type, the allowed ones and the edges included."""
    default = spec.default
    if spec.choices is not None:
        return st.one_of(st.sampled_from(spec.choices), odd_text)
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        edges = [v for v in (spec.low, spec.high) if v is not None]
        near = [int(v) + d for v in edges for d in (-1, 0, 1)]
        return st.one_of(st.integers(-(2**63), 2**63 - 1), st.sampled_from(near or [0]))
    if isinstance(default, float):
        edges = [v for v in (spec.low, spec.high) if v is not None]
        near = [math.nextafter(v, d) for v in edges for d in (-math.inf, math.inf)]
        return st.one_of(odd_floats, st.sampled_from([*edges, *near] or [0.0]))
    if isinstance(default, str):
        return odd_text
    if spec.array_type == "string":
        return st.lists(st.one_of(st.sampled_from("ABCDEFGHZ"), odd_text), max_size=5)
    return st.lists(odd_floats, max_size=5)


def _parameter_sets(node: str) -> st.SearchStrategy[dict[str, Any]]:
    specs = MODULES[node].PARAMS
    one = st.sampled_from(specs).flatmap(lambda s: _values(s).map(lambda v: {s.name: v}))
    few = st.lists(one, min_size=1, max_size=3).map(
        lambda ds: {k: v for d in ds for k, v in d.items()}
    )
    return few


def _usable(node: str, config: Any) -> None:
    """What an accepted configuration must be: its derived values computable and finite."""
    if node == "road_profile_node":
        assert config.timing.dt_ns >= 1 and config.timing.samples >= 1
        assert config.spec.n_components >= 1
        assert math.isfinite(float(config.speed.speed(0.0)))
    elif node == "quarter_car_node":
        assert all(math.isfinite(f) for f in config.vehicle.natural_frequencies_hz)
    elif node == "boost_converter_node":
        flat = config.as_flat()
        assert MODULES[node].from_params(flat) == config  # the flat form round-trips
        assert math.isfinite(config.machine.force_limit_n)
    else:
        assert config.decision.soc_floor < config.decision.soc_ceiling


@pytest.mark.parametrize("node", NODE_NAMES)
def test_any_typed_value_is_accepted_and_usable_or_refused_by_name(node: str) -> None:
    @FUZZ
    @given(_parameter_sets(node))
    def check(values: dict[str, Any]) -> None:
        try:
            config = MODULES[node].from_params(values)
        except ValueError as exc:
            message = str(exc)
            assert "\n" not in message
            assert any(name in message for name in values), (values, message)
            return
        _usable(node, config)

    check()


# --------------------------------------------------------------------------- params files

scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False),
    st.text(max_size=8),
)
names = st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True)
ros_values = st.one_of(
    scalars,
    st.lists(st.booleans(), max_size=3),
    st.lists(st.integers(-(2**63), 2**63 - 1), max_size=3),
    st.lists(st.floats(allow_nan=False), max_size=3),
    st.lists(st.text(max_size=6), max_size=3),
)
yaml_trees = st.recursive(
    st.one_of(scalars, st.none()),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=12,
)


def _assert_ros_typed(data: dict[str, dict[str, Any]]) -> None:
    for node, params in data.items():
        assert isinstance(node, str)
        for name, value in params.items():
            assert isinstance(name, str) and name
            items = value if isinstance(value, list) else [value]
            assert all(type(v) in (bool, int, float, str) for v in items)
            assert len({type(v) for v in items}) <= 1


@FUZZ
@given(yaml_trees, st.booleans())
def test_any_yaml_document_is_read_or_refused(tree: Any, wrap: bool) -> None:
    doc = {"road_profile_node": {"ros__parameters": tree}} if wrap else tree
    text = yaml.safe_dump(doc, default_flow_style=None)
    try:
        _assert_ros_typed(parse_params_text(text))
    except ParamsFileError as exc:
        assert "\n" not in str(exc)


@FUZZ
@given(
    st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1")))
)
def test_any_text_is_read_or_refused(text: str) -> None:
    try:
        _assert_ros_typed(parse_params_text(text))
    except ParamsFileError as exc:
        assert "\n" not in str(exc)


@FUZZ
@given(st.binary(max_size=300))
def test_any_bytes_in_a_file_are_read_or_refused(tmp_path: Path, raw: bytes) -> None:
    path = tmp_path / "fuzz.yaml"
    path.write_bytes(raw)
    try:
        _assert_ros_typed(read_params_file(path))
    except ParamsFileError as exc:
        assert "\n" not in str(exc)


@FUZZ
@given(st.dictionaries(names, ros_values, max_size=6))
def test_what_is_written_is_read_back(tmp_path: Path, values: dict[str, Any]) -> None:
    assume(all(not isinstance(v, list) or v for v in values.values()))  # [] has no type
    items = [x for v in values.values() for x in (v if isinstance(v, list) else [v])]
    if any(isinstance(x, float) and 0.0 < abs(x) < sys.float_info.min for x in items):
        with pytest.raises(ParamsFileError, match="subnormal"):  # rcl would read text
            write_params_file(tmp_path / "o.yaml", {"some_node": values})
        return
    path = write_params_file(tmp_path / "o.yaml", {"some_node": values})
    assert read_params_file(path) == ({"some_node": values} if values else {})


# --------------------------------------------------------------------------- simulate's line

HOSTILE_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "1e400", "1e-400", "abc", "", "1e308"]
OPTIONS: list[tuple[str, st.SearchStrategy[str] | None]] = [
    ("--duration", st.sampled_from([*HOSTILE_NUMBERS, "0.1", "2"])),
    ("--speed-kmh", st.sampled_from([*HOSTILE_NUMBERS, "60"])),
    ("--seed", st.sampled_from([*HOSTILE_NUMBERS, "3", "99999999999999999999"])),
    ("--phi0", st.sampled_from([*HOSTILE_NUMBERS, "1e-5"])),
    ("--road-class", st.sampled_from(["C", "Z", "", "c"])),
    ("--rate-factor", st.sampled_from([*HOSTILE_NUMBERS, "2"])),
    ("--timeout", st.sampled_from([*HOSTILE_NUMBERS, "5"])),
    ("--time-mode", st.sampled_from(["lockstep", "paced", "bogus"])),
    ("--processes", st.sampled_from(["composed", "multi", "bogus"])),
    ("--preference", st.sampled_from(["comfort", "bogus"])),
    (
        "--set",
        st.builds(
            lambda node, param, value: f"{node}.{param}={value}",
            st.sampled_from([*NODE_NAMES, "nobody", ""]),
            st.sampled_from(
                [
                    "m1",
                    "state_decimation",
                    "physics_rate_hz",
                    "seed",
                    "duration",
                    "machine_constant_n_per_a",
                    "coil_inductance_h",
                    "soc_floor",
                    "typo",
                ]
            ),
            st.sampled_from(
                [
                    *HOSTILE_NUMBERS,
                    "7",
                    "1.0e-300",
                    "[1",
                    "&a 1",
                    "!!str x",
                    "y",
                    "[0, 1.5]",
                    "{a: 1}",
                ]
            ),
        ),
    ),
    ("--params-file", st.sampled_from(["/nonexistent.yaml", "/dev/zero", "/", ""])),
    ("--replay-road", st.sampled_from(["/nonexistent", "/dev/null"])),
    ("--bogus", None),
]


@st.composite
def command_lines(draw: st.DrawFn) -> list[str]:
    argv: list[str] = []
    for _ in range(draw(st.integers(0, 4))):
        option, values = draw(st.sampled_from(OPTIONS))
        argv.append(option)
        if values is not None:
            argv.append(draw(values))
    return argv


@settings(FUZZ, max_examples=120)
@given(command_lines())
def test_any_command_line_is_prepared_or_refused(tmp_path: Path, argv: list[str]) -> None:
    from regen_suspension.bag import BagError
    from regen_suspension.simulate import SimulationError, prepare

    try:
        _args, files, n_blocks, block_ns = prepare([*argv, "--out", str(tmp_path / "out")])
    except SystemExit as exc:
        assert exc.code != 0
    except (ParamsFileError, SimulationError, BagError) as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert n_blocks >= 1 and block_ns >= 1
        assert all(Path(f).is_file() for f in files)
