"""One precedence for parameters: later files over earlier ones, -p over files (issue 11).

rcl applies every ``/**`` entry and every ``-p`` before any node section, whatever the
order; :mod:`regen_graph.overrides` is what each node and ``simulate`` compute instead.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from regen_graph.overrides import CommandLine, OverrideError, matches, node_overrides
from regen_graph.params_file import ParamsFileError, params_sections

ROAD = "/road_profile_node"


def write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_a_later_files_wildcard_wins_over_an_earlier_files_node_section(tmp_path: Path) -> None:
    """Issue 11: ``wild.yaml`` = ``/**: {duration: 10, road_class: D}`` after a file with
    the road's own section ran class C for 120 s under launch and simulate."""
    first = write(
        tmp_path, "a.yaml", "road_profile_node:\n  ros__parameters:\n    duration: 120.0\n"
    )
    wild = write(
        tmp_path, "wild.yaml", "/**:\n  ros__parameters:\n    duration: 10.0\n    road_class: D\n"
    )
    o = node_overrides(ROAD, [first, wild])
    assert o.values == {"duration": 10.0, "road_class": "D"}
    assert o.sources["duration"] == f"{wild} (/**)"
    # The other way round, the node's own section of the later file wins.
    assert node_overrides(ROAD, [wild, first]).values["duration"] == 120.0


def test_p_wins_over_every_file_and_section(tmp_path: Path) -> None:
    """Issue 11: ``-p duration:=10.0`` after two files with the road's section ran 2400
    blocks (rcl puts -p in /**, under every node section)."""
    a = write(tmp_path, "a.yaml", "road_profile_node:\n  ros__parameters:\n    duration: 120.0\n")
    b = write(tmp_path, "b.yaml", "/**:\n  ros__parameters:\n    time_mode: lockstep\n")
    line = CommandLine.parse(
        [
            *("road_profile_node", "--ros-args", "--params-file", a, "--params-file", b),
            *("-p", "duration:=10.0", "-p", "time_mode:=paced"),
        ]
    )
    assert line.params_files == (a, b)
    o = node_overrides(ROAD, line.params_files, line.params)
    assert o.values == {"duration": 10.0, "time_mode": "paced"}
    assert o.own == {"duration", "time_mode"}


def test_within_a_file_the_node_section_wins_over_the_wildcard(tmp_path: Path) -> None:
    f = write(
        tmp_path,
        "x.yaml",
        "road_profile_node:\n  ros__parameters:\n    seed: 3\n"
        "/**:\n  ros__parameters:\n    seed: 9\n    m1: 300.0\n",
    )
    o = node_overrides(ROAD, [f])
    assert o.values == {"seed": 3, "m1": 300.0}
    assert o.own == {"seed"}  # m1 came from /**: it may be another node's


def test_sections_match_as_rcl_does_and_a_bare_name_follows_the_namespace(tmp_path: Path) -> None:
    f = write(
        tmp_path,
        "k.yaml",
        "/**:\n  ros__parameters: {a: 1}\n"
        "road:\n  ros__parameters: {b: 2}\n"
        "/ns/road:\n  ros__parameters: {c: 3}\n"
        "/**/road:\n  ros__parameters: {d: 4}\n"
        "/*/road:\n  ros__parameters: {e: 5}\n"
        "ns:\n  road:\n    ros__parameters: {f: 6}\n"
        "/other:\n  ros__parameters: {g: 7}\n",
    )
    assert node_overrides("/road", [f]).values == {"a": 1, "d": 4, "b": 2}
    assert node_overrides("/ns/road", [f]).values == {
        "a": 1,
        "d": 4,
        "e": 5,
        "b": 2,
        "c": 3,
        "f": 6,
    }
    assert node_overrides("/ns/deep/road", [f]).values == {"a": 1, "d": 4, "b": 2}
    assert (
        matches("/**", "/x/y")
        and matches("road", "/car2/road")
        and not matches("/road", "/a/road")
    )


def test_a_node_prefixed_p_is_for_that_node_only() -> None:
    line = CommandLine.parse(
        ["x", "--ros-args", "-p", "quarter_car_node:m1:=250.0", "-p", "m1:=1.0"]
    )
    assert node_overrides("/quarter_car_node", (), line.params).values == {"m1": 250.0}
    assert node_overrides("/road_profile_node", (), line.params).values == {"m1": 1.0}


def test_values_are_typed_as_rcl_types_them(tmp_path: Path) -> None:
    f = write(
        tmp_path,
        "t.yaml",
        "n:\n  ros__parameters:\n    a: 1e3\n    b: 1.5e-3\n    c: 2\n    d: .inf\n"
        "    e: '1e3'\n    f: true\n    g: [1.0, 2.5]\n",
    )
    data = node_overrides("/n", [f]).values
    assert data == {
        "a": 1000.0,
        "b": 0.0015,
        "c": 2,
        "d": float("inf"),
        "e": "1e3",
        "f": True,
        "g": [1.0, 2.5],
    }
    assert isinstance(data["a"], float) and isinstance(data["c"], int)
    line = CommandLine.parse(["x", "--ros-args", "-p", "a:=1e3", "-p", "w:=[recorder]"])
    assert node_overrides("/n", (), line.params).values == {"a": 1000.0, "w": ["recorder"]}
    # launch_ros writes a launch file's lists as Python tuples
    text = "n:\n  ros__parameters:\n    w: !!python/tuple\n    - recorder\n"
    assert params_sections(text) == [("n", {"w": ["recorder"]})]


def test_unreadable_files_and_arguments_are_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ParamsFileError, match="does not exist"):
        node_overrides(ROAD, [str(tmp_path / "missing.yaml")])
    bad = write(tmp_path, "bad.yaml", "road_profile_node: 3\n")
    with pytest.raises(ParamsFileError, match="no ros__parameters"):
        node_overrides(ROAD, [bad])
    with pytest.raises(OverrideError, match="name:=value"):
        CommandLine.parse(["x", "--ros-args", "-p", "duration"])
    with pytest.raises(OverrideError, match="needs a value"):
        CommandLine.parse(["x", "--ros-args", "--params-file"])


def test_nested_parameters_flatten_with_dots() -> None:
    out = params_sections("n:\n  ros__parameters:\n    a: {b: 1}\n")
    assert out == [("n", {"a.b": 1})]
    nested = params_sections("car2:\n  road:\n    ros__parameters:\n      a: 1\n")
    assert nested == [("/car2/road", {"a": 1})]


def test_arguments_outside_ros_args_are_not_parameters() -> None:
    line = CommandLine.parse(
        ["record", "-p", "x:=1", "--ros-args", "-r", "__ns:=/a", "--", "-p", "y:=2"]
    )
    assert line.params == ()
