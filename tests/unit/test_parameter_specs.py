"""What a parameter says it allows is what it allows; types are strict (issues 11 and 15)."""

from __future__ import annotations

import importlib
import math

import pytest

from regen_graph.contract import NODE_NAMES
from regen_graph.parameters import GRAPH_PARAMS, ParameterError, ParamSpec, resolve

SPECS = [
    s for node in NODE_NAMES for s in importlib.import_module(f"{node}.config").PARAMS
] + list(GRAPH_PARAMS)


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_the_allowed_text_never_offers_what_check_refuses(spec: ParamSpec) -> None:
    """Issue 11: descriptions said ``allowed [0, inf]`` while ``.inf`` is refused."""
    text = spec.allowed()
    assert "inf" not in text, text
    if spec.kind in ("double", "double[]"):
        assert "finite" in text
        value = [math.inf] if spec.kind == "double[]" else math.inf
        assert spec.check(value) is not None


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_every_descriptor_states_its_constraints(spec: ParamSpec) -> None:
    d = spec.descriptor()
    assert d.additional_constraints == f"allowed {spec.allowed()}"
    if spec.choices is not None:  # issue 11: enums showed empty constraints
        assert all(repr(c) in d.additional_constraints for c in spec.choices)
    if spec.kind == "double" and not spec.low_exclusive and (spec.low, spec.high) != (None, None):
        (r,) = d.floating_point_range
        assert r.from_value == (-math.inf if spec.low is None else spec.low)
        assert r.to_value == (math.inf if spec.high is None else spec.high)
    if spec.kind == "integer" and spec.low is not None and spec.high is not None:
        (r,) = d.integer_range
        assert (r.from_value, r.to_value) == (spec.low, spec.high)


def test_types_are_strict() -> None:
    """Issue 15: ``seed=2.5`` ran seed 1 and ``m1=true`` a 1 kg body."""
    seed = ParamSpec("seed", 1, "seed", low=0, high=10)
    m1 = ParamSpec("m1", 300.0, "mass", "kg", low=0.0, high=1e5, low_exclusive=True)
    with pytest.raises(ParameterError, match=r"seed = 2\.5 is a double; the parameter is integer"):
        seed.coerce(2.5)
    with pytest.raises(ParameterError, match="m1 = True is a bool; the parameter is double"):
        m1.coerce(True)
    with pytest.raises(ParameterError, match="m1 = '300' is text"):
        m1.coerce("300")
    assert m1.coerce(250) == 250.0 and isinstance(m1.coerce(250), float)  # 50 for 50.0
    arr = ParamSpec("t", [], "times", "s", low=0.0, array_type="double")
    assert arr.coerce([1, 2.5]) == [1.0, 2.5]
    with pytest.raises(ParameterError):
        arr.coerce([True])
    with pytest.raises(ParameterError, match="unknown parameter"):
        resolve([seed], {"sead": 3})
    with pytest.raises(ParameterError, match="is a double"):
        resolve([seed], {"seed": 2.5})
