"""What simulate reads from a params file is what rcl gives the nodes (rcl as the oracle)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hostile_inputs import RCL_SCALARS
from regen_suspension.params import read_params_file, write_params_file

pytestmark = pytest.mark.ros


def _rcl_reads(path: Path, node_name: str) -> dict[str, object]:
    """The parameters rcl gives a node started with ``--params-file path``."""
    import rclpy
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=context)
    try:
        node = Node(
            node_name,
            context=context,
            automatically_declare_parameters_from_overrides=True,
            start_parameter_services=False,
        )
        values = {
            name: p.value
            for name, p in node.get_parameters_by_prefix("").items()
            if name not in ("use_sim_time", "start_type_description_service")
        }
        node.destroy_node()
        return values
    finally:
        rclpy.try_shutdown(context=context)


def _plain(value: object) -> object:
    """rclpy's array values (array.array, tuples) as lists."""
    return list(value) if isinstance(value, (list, tuple)) or hasattr(value, "typecode") else value


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def test_rcl_reads_every_scalar_as_the_params_reader_does(tmp_path: Path) -> None:
    lines = ["probe_node:", "  ros__parameters:"]
    lines += [f"    p{i}: {text}" for i, (text, _) in enumerate(RCL_SCALARS)]
    lines += ["    nan: .nan", "    doubles: [0.0, 1e5, -2.5]", "    words: ['y', C, '1e5', x]"]
    lines += ["    group:", "      inner: 010"]
    path = tmp_path / "probe.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    ours = read_params_file(path)["probe_node"]
    theirs = _rcl_reads(path, "probe_node")
    assert set(theirs) == set(ours)
    different = {n: (ours[n], theirs[n]) for n in ours if not _same(ours[n], _plain(theirs[n]))}
    assert not different


def test_what_simulate_writes_rcl_reads_back(tmp_path: Path) -> None:
    values = {"a": "y", "b": "1e5", "c": 1e5, "d": "null", "e": ["Y", "x"], "f": 7, "g": True}
    path = write_params_file(tmp_path / "o.yaml", {"probe_node": values})
    theirs = _rcl_reads(path, "probe_node")
    assert {n: _plain(v) for n, v in theirs.items()} == values
