"""ROS 2 params files: load, merge and write them (the runner's view of the configuration).

A params file maps a node name (or the wildcard ``/**``) to ``ros__parameters``. Later
files override earlier ones, and within a file a node's own section overrides the
wildcard (:mod:`regen_graph.overrides`, the one precedence; rcl puts every wildcard entry
under every node section whatever the order).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

WILDCARD = "/**"


class ParamsFileError(ValueError):
    """A params file that cannot be read or does not have the ROS 2 layout."""


def read_params_file(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Read one params file into {node or wildcard: {param: value}}."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParamsFileError(f"params file {p} does not exist") from None
    except yaml.YAMLError as exc:
        raise ParamsFileError(f"params file {p} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ParamsFileError(f"params file {p} must map node names to ros__parameters")
    out: dict[str, dict[str, Any]] = {}
    for node, section in data.items():
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ParamsFileError(
                f"params file {p}: section {node!r} has no ros__parameters mapping"
            )
        params = section["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ParamsFileError(f"params file {p}: {node}.ros__parameters must be a mapping")
        out[str(node).lstrip("/") if node != WILDCARD else WILDCARD] = dict(params)
    return out


def effective_params(files: Iterable[str | os.PathLike[str]], node: str) -> dict[str, Any]:
    """The parameters ``node`` (in the root namespace) gets from ``files``.

    In the one precedence every executable applies (:mod:`regen_graph.overrides`).
    """
    from regen_graph.overrides import OverrideError, node_overrides

    paths = [str(f) for f in files]
    for f in paths:
        read_params_file(f)  # the clear messages for a file that cannot be read
    try:
        return node_overrides(f"/{node}", paths).values
    except OverrideError as exc:
        raise ParamsFileError(str(exc)) from exc


def write_params_file(
    path: str | os.PathLike[str], sections: Mapping[str, Mapping[str, Any]]
) -> Path:
    """Write {node: {param: value}} as a ROS 2 params file."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = {node: {"ros__parameters": dict(values)} for node, values in sections.items() if values}
    p.write_text(yaml.safe_dump(doc, sort_keys=True), encoding="utf-8")
    return p


def installed_config(name: str) -> Path:
    """A params file installed in ``share/regen_suspension/config`` (or the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("regen_suspension")) / "config" / name
        if share.exists():
            return share
    except (ImportError, LookupError, ValueError, OSError):
        pass
    here = Path(__file__).resolve().parents[1] / "config" / name
    if here.exists():
        return here
    raise ParamsFileError(f"no installed params file named {name}")


def parameters_markdown() -> str:
    """The parameter reference of every node (docs/parameters.md), from their declarations."""
    import importlib

    lines = [
        "# Node parameters",
        "",
        "Generated from the nodes' declarations (`python -m regen_suspension.params`);",
        "a test checks that this file matches them. The defaults are the default scenario",
        "(each is the default of the core dataclass it configures), so a node started",
        "without a params file runs the same graph. Every parameter is declared with a",
        "descriptor (`ros2 param describe`), is checked at start (a bad value ends the node",
        "with its name, value and range) and, unless read-only, may change at run time (a",
        "bad value is refused with the reason and the node keeps its last good set).",
        "",
        "The controller has no vehicle and no power chain of its own: it designs its laws",
        "for the vehicle the car publishes on `/suspension/vehicle` and respects the limits",
        "of the chain the converter publishes on `/converter/chain`; set those on the car",
        "and on the converter.",
    ]
    header = ["| parameter | default | allowed | description |", "|---|---|---|---|"]
    for node in (
        "road_profile_node",
        "quarter_car_node",
        "harvest_controller",
        "boost_converter_node",
    ):
        module = importlib.import_module(f"{node}.config")
        lines += ["", f"## {node}", "", *header]
        lines += [_row(spec) for spec in module.PARAMS]
    from regen_graph.parameters import GRAPH_PARAMS

    lines += ["", "## Every node of the loop", "", *header]
    lines += [_row(spec) for spec in GRAPH_PARAMS]
    return "\n".join(lines) + "\n"


def _row(spec: Any) -> str:
    default = "[]" if spec.default == [] else spec.default
    ro = " (read-only)" if spec.read_only else ""
    return f"| `{spec.name}` | {default} | {spec.allowed()} | {spec.description}{ro} |"


if __name__ == "__main__":
    import sys

    sys.stdout.write(parameters_markdown())
