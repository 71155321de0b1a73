"""A node's parameter overrides from its command line, in one documented precedence (no rclpy).

rcl merges every params file and every ``-p`` into one set and applies the ``/**``
entries (where a plain ``-p`` lands too) before the node's own section, whatever the order
on the command line: a later file's ``/**`` does not override an earlier file's node
section, and ``-p duration:=10`` loses to ``duration`` in any node section. The project's
precedence is the one users expect, and every executable applies it itself
(:func:`node_overrides`, called by :mod:`regen_graph.node_support` and by ``simulate``):

1. the params files in command-line order, a later file winning over an earlier one;
   within one file the ``/**`` section, then wildcard sections (``/**/road_profile_node``),
   then the node's own section (``road_profile_node`` or ``/ns/road_profile_node``);
2. then ``-p name:=value`` in command-line order, over every file, for ``/**`` and node
   sections alike (``-p node:name:=value``, aimed at one node, over a plain ``-p``).

Sections match a node as rcl matches them, with one difference: a key that is a bare node
name (``road_profile_node``) names that node in whatever namespace it runs, as a relative
name does (rcl reads it as ``/road_profile_node``, so ``-r __ns:=/car2`` would leave the
node without its section). A key with a ``/`` is absolute (``/car2/road_profile_node``),
nested keys are namespaces (``car2: {road_profile_node: ...}`` is
``/car2/road_profile_node``), ``*`` is one name and ``**`` any number of them. Values are
read and typed as rcl reads and types them (:mod:`regen_graph.params_file`).

A name set in a section aimed at the node (any but ``/**``) or by ``-p`` is the node's own:
the node refuses it when it has no such parameter (a typo). A ``/**`` entry may be meant for
another node, so only ``simulate``, which knows every node, can refuse an unknown one there.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from regen_graph.params_file import WILDCARD, ParamsFileError, parse_value, read_sections


class OverrideError(ParamsFileError):
    """A ``-p`` or ``--params-file`` argument that cannot be read (names the argument)."""


def _pattern(key: str) -> re.Pattern[str]:
    parts = []
    for token in key.strip("/").split("/"):
        if token == "**":
            parts.append(r"(?:/[^/]+)*")
        elif token == "*":
            parts.append(r"/[^/]+")
        else:
            parts.append("/" + re.escape(token))
    return re.compile("".join(parts) + "$")


def matches(key: str, fqn: str) -> bool:
    """True when a section key names the node ``fqn``.

    A bare node name names the node of that name in any namespace; any other key is an
    absolute name, with ``*`` for one name and ``**`` for any number of them.
    """
    if key == WILDCARD:
        return True
    if "/" not in key:
        return fqn.rsplit("/", 1)[-1] == key
    return _pattern(key).match(fqn) is not None


def _rank(key: str) -> int:
    """Within one file: ``/**`` first, then wildcard sections, the node's own last."""
    if key == WILDCARD:
        return 0
    return 1 if "*" in key else 2


@dataclass(frozen=True)
class CommandLine:
    """What the ROS arguments of a command line say about parameters.

    Attributes:
        params_files: ``--params-file`` arguments, in order.
        params: ``-p [node:]name:=value`` arguments, in order: (node or "", name, value).
    """

    params_files: tuple[str, ...] = ()
    params: tuple[tuple[str, str, Any], ...] = ()

    _WITH_VALUE = frozenset(
        {
            "-r",
            "--remap",
            "-e",
            "--enclave",
            "--log-level",
            "--log-file-name",
            "--log-config-file",
        }
    )

    @classmethod
    def parse(cls, argv: Sequence[str]) -> CommandLine:
        """The parameter arguments of the ``--ros-args ... [--]`` parts of ``argv``.

        Raises:
            OverrideError: a ``-p`` without ``name:=value``, or an option without its value.
        """
        files: list[str] = []
        params: list[tuple[str, str, Any]] = []
        inside = False
        items = list(argv)
        i = 0
        while i < len(items):
            arg = items[i]
            i += 1
            if arg == "--ros-args":
                inside = True
                continue
            if not inside:
                continue
            if arg == "--":
                inside = False
                continue
            if arg in ("-p", "--param", "--params-file") or arg in cls._WITH_VALUE:
                if i >= len(items):
                    raise OverrideError(f"{arg} needs a value")
                value = items[i]
                i += 1
                if arg == "--params-file":
                    files.append(value)
                elif arg in ("-p", "--param"):
                    params.append(cls._param(value))
        return cls(tuple(files), tuple(params))

    @staticmethod
    def _param(rule: str) -> tuple[str, str, Any]:
        name, sep, text = rule.partition(":=")
        if not sep or not name:
            raise OverrideError(f"-p {rule!r}: expected name:=value (or node:name:=value)")
        node, _, param = name.rpartition(":")
        try:
            value = parse_value(text, f"-p {rule!r}") if text.strip() else text
        except ParamsFileError:
            value = text  # rcl takes what is not a value of a ROS type as a string
        return node, param, value


@dataclass(frozen=True)
class Overrides:
    """The parameters a node gets from its command line.

    Attributes:
        values: Name → value, in the documented precedence.
        sources: Name → where the winning value came from (file and section, or ``-p``).
        own: Names set by a section aimed at this node or by ``-p`` (not only ``/**``).
    """

    values: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    own: frozenset[str] = frozenset()


def node_overrides(
    fqn: str,
    files: Sequence[str | Path] = (),
    params: Sequence[tuple[str, str, Any]] = (),
) -> Overrides:
    """The parameters of the node ``fqn`` (``/ns/name``) from params files and ``-p``.

    Args:
        fqn: The node's fully qualified name.
        files: Params files, in command-line order.
        params: ``-p`` arguments as :attr:`CommandLine.params`.

    Raises:
        OverrideError: a file that cannot be read or is not a params file.
    """
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    own: set[str] = set()
    for f in files:
        chosen = [(k, s) for k, s in read_sections(f) if matches(k, fqn)]
        for key, section in sorted(chosen, key=lambda ks: _rank(ks[0])):  # stable
            for name, value in section.items():
                values[name] = value
                sources[name] = f"{f} ({key})"
                if key != WILDCARD:
                    own.add(name)
    for node, name, value in sorted(params, key=lambda p: bool(p[0])):  # stable
        if node and not matches(node, fqn):
            continue
        values[name] = value
        sources[name] = f"-p {node + ':' if node else ''}{name}"
        own.add(name)
    return Overrides(values, sources, frozenset(own))
