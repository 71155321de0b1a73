"""ROS 2 params files for the tools: the one reader, the merge for a node, the installed ones.

The reader and the writer live in :mod:`regen_graph.params_file` (the nodes read their
overrides with it too; re-exported here); the precedence is :mod:`regen_graph.overrides`
(later files over earlier ones, within a file a node's own section over the wildcard: the
one precedence every executable applies; rcl puts every wildcard entry under every node
section whatever the order).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from regen_graph.params_file import (
    MAX_PARAMS_FILE_BYTES,
    WILDCARD,
    ParamsFileError,
    parse_params_text,
    parse_value,
    read_params_file,
    read_text_file,
    write_params_file,
)

__all__ = [
    "MAX_PARAMS_FILE_BYTES",
    "WILDCARD",
    "ParamsFileError",
    "effective_params",
    "installed_config",
    "parameters_markdown",
    "parse_params_text",
    "parse_value",
    "read_params_file",
    "read_text_file",
    "write_params_file",
]


def effective_params(files: Iterable[str | os.PathLike[str]], node: str) -> dict[str, Any]:
    """The parameters ``node`` (in the root namespace) gets from ``files``.

    In the one precedence every executable applies (:mod:`regen_graph.overrides`).

    Raises:
        ParamsFileError: a file that cannot be read or is not a params file.
    """
    from regen_graph.overrides import node_overrides

    return node_overrides(f"/{node}", [str(f) for f in files]).values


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
