"""ROS 2 params files read by rcl's rules, and written so that rcl reads back the same (no rclpy).

One reader for every executable: the nodes (their overrides, :mod:`regen_graph.overrides`),
``simulate``, the launch file's checks and the tools. A file is read only when it is a
regular UTF-8 file of at most :data:`MAX_PARAMS_FILE_BYTES`; YAML anchors, aliases, tags
(but the ``!!python/tuple`` launch_ros writes for a list), duplicate keys and several
documents are refused, as are arrays that mix types; scalars are typed as rcl types them.
Every refusal is a :class:`ParamsFileError` of one line that names the file and the line.

A file maps node keys to ``ros__parameters``: a bare node name (``road_profile_node``),
the wildcard ``/**`` or an absolute name (``/car2/road_profile_node``,
``/**/road_profile_node``); nested mappings are namespaces (``car2: {road_profile_node:
{ros__parameters: ...}}`` is ``/car2/road_profile_node``); nested parameter mappings give
dotted names.
"""

from __future__ import annotations

import math
import os
import re
import stat
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

WILDCARD = "/**"
ROS_PARAMETERS = "ros__parameters"

TUPLE_TAG = "tag:yaml.org,2002:python/tuple"
"""The tag launch_ros writes on a list of a launch file's ``parameters=[{...}]`` (it dumps
them as tuples); rcl ignores it, so the reader takes it on a sequence."""

MAX_PARAMS_FILE_BYTES = 1 << 20
"""The largest params file read (1 MiB; a scenario's overrides take a few kB): a file
that is larger, or that never ends (a FIFO, ``/dev/zero``), is refused unread."""

_INT64 = (-(2**63), 2**63 - 1)

# rcl's YAML parser (rcl_yaml_param_parser/src/parse.c, get_value) types a plain scalar
# as a bool by these words, else as an integer by strtol(base 0), else as a double by
# strtod, else as a string; a quoted scalar is always a string. PyYAML's YAML 1.1
# resolver differs (it reads 1e5 as a string, 010 as 8, ~ and null as None, 2020-01-01
# as a date), so the files are read here by rcl's rules: what simulate checks is what
# the nodes get.
_TRUE = frozenset(("Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"))
_FALSE = frozenset(("N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"))
_SPECIAL_FLOATS = {
    f"{sign}.{word}": value
    for sign, factor in (("", 1.0), ("+", 1.0), ("-", -1.0))
    for word, value in (
        *((w, factor * math.inf) for w in ("inf", "Inf", "INF")),
        *((w, math.nan) for w in ("nan", "NaN", "NAN") if sign == ""),
    )
}
_STRTOL = re.compile(r"[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
_STRTOD = re.compile(r"[+-]?(((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?)|inf|infinity|nan)", re.IGNORECASE)
_STRTOD_HEX = re.compile(r"[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)([pP][+-]?\d+)?")


class ParamsFileError(ValueError):
    """A params file that cannot be read or does not have the ROS 2 layout."""


def read_text_file(p: Path, what: str = "params file") -> str:
    """The text of a regular UTF-8 file of at most MAX_PARAMS_FILE_BYTES (``what`` names it).

    Raises:
        ParamsFileError: a missing, unreadable, special, too large or non-UTF-8 file.
    """
    if str(p) in ("", "."):
        raise ParamsFileError(f"the {what} path is empty")
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ParamsFileError(f"{what} {p} does not exist") from None
    except OSError as exc:
        raise ParamsFileError(f"{what} {p}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ParamsFileError(f"{what} {p} is a directory, not a YAML file")
    if not stat.S_ISREG(st.st_mode):
        raise ParamsFileError(f"{what} {p} is not a regular file (a device, FIFO or socket)")
    if st.st_size > MAX_PARAMS_FILE_BYTES:
        raise ParamsFileError(
            f"{what} {p} is {st.st_size} bytes; at most {MAX_PARAMS_FILE_BYTES} are read"
        )
    try:
        with p.open("rb") as f:
            data = f.read(MAX_PARAMS_FILE_BYTES + 1)
    except OSError as exc:
        raise ParamsFileError(f"{what} {p}: {exc.strerror or exc}") from None
    if len(data) > MAX_PARAMS_FILE_BYTES:
        raise ParamsFileError(f"{what} {p} grew past {MAX_PARAMS_FILE_BYTES} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParamsFileError(
            f"{what} {p} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})"
        ) from None


def _line(node: yaml.Node | yaml.Event) -> int:
    return int(node.start_mark.line) + 1


def _compose(text: str, where: str) -> yaml.Node | None:
    """The YAML node tree of ``text``, refusing what rcl's parser does not take."""
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
                raise ParamsFileError(
                    f"{where}, line {_line(event)}: YAML anchors and aliases (&name, *name) "
                    "are not supported by ROS 2's params file parser; write the values out"
                )
            tag = getattr(event, "tag", None)
            plain = isinstance(event, yaml.ScalarEvent) and tag == "!"
            launch_list = isinstance(event, yaml.SequenceStartEvent) and tag == TUPLE_TAG
            if tag is not None and not (plain or launch_list):
                raise ParamsFileError(
                    f"{where}, line {_line(event)}: YAML tag {tag} is not supported in a "
                    "params file"
                )
        return yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:  # one line: the problem and where it is
        mark = exc.problem_mark
        at = f", line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = exc.problem or exc.context or "unreadable"
        raise ParamsFileError(f"{where} is not valid YAML{at}: {problem}") from None
    except yaml.YAMLError as exc:
        raise ParamsFileError(f"{where} is not valid YAML: {' '.join(str(exc).split())}") from None


def _out_of_range(text: str, number: float) -> bool:
    """True where strtod sets ERANGE: overflow to ±inf, or underflow below DBL_MIN."""
    if math.isinf(number):
        return text.lstrip("+-").lower() not in ("inf", "infinity")
    if abs(number) >= sys.float_info.min or math.isnan(number):
        return False
    mantissa = re.split(r"[pP]" if _STRTOD_HEX.fullmatch(text) else r"[eE]", text)[0]
    digits = mantissa.lstrip("+-")
    digits = digits[2:] if digits[:2] in ("0x", "0X") else digits
    return any(c not in "0." for c in digits)


def _scalar(node: yaml.ScalarNode) -> bool | int | float | str:
    """A scalar typed by rcl's rules (see the note above)."""
    value = str(node.value)
    if node.style in ("'", '"'):
        return value
    if value in _TRUE:
        return True
    if value in _FALSE:
        return False
    if _STRTOL.fullmatch(value):
        digits = value.lstrip("+-")
        sign = -1 if value.startswith("-") else 1
        base = 16 if digits[:2] in ("0x", "0X") else 8 if digits.startswith("0") else 10
        integer = sign * int(digits[2:] if base == 16 else digits, base)
        if _INT64[0] <= integer <= _INT64[1]:
            return integer
        # strtol overflows (ERANGE): rcl tries a double next
    if value in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[value]
    number: float | None = None
    if _STRTOD.fullmatch(value):
        number = float(value)
    elif _STRTOD_HEX.fullmatch(value):
        number = float.fromhex(value)
    if number is not None and not _out_of_range(value, number):
        return number
    return value


_TYPE_NAMES = {bool: "bool", int: "integer", float: "double", str: "string"}


def _parameter(node: yaml.Node, where: str, name: str) -> Any:
    """One parameter's value: a scalar, or a sequence of scalars of one type (as rcl)."""
    if isinstance(node, yaml.ScalarNode):
        if node.value == "" and node.style not in ("'", '"'):
            raise ParamsFileError(f"{where}, line {_line(node)}: {name} has no value")
        return _scalar(node)
    if isinstance(node, yaml.SequenceNode):
        values: list[Any] = []
        for item in node.value:
            if not isinstance(item, yaml.ScalarNode) or (item.value == "" and not item.style):
                raise ParamsFileError(
                    f"{where}, line {_line(item)}: {name} must be a list of plain values "
                    "(no nested lists or mappings, no empty items)"
                )
            value = _scalar(item)
            if values and type(value) is not type(values[0]):
                raise ParamsFileError(
                    f"{where}, line {_line(item)}: {name} mixes "
                    f"{_TYPE_NAMES[type(values[0])]} and {_TYPE_NAMES[type(value)]} values; "
                    "a ROS 2 array holds one type (write 0.0, not 0, in a list of doubles)"
                )
            values.append(value)
        return values
    raise ParamsFileError(f"{where}, line {_line(node)}: {name} has a value of no ROS type")


def _mapping(node: yaml.Node, where: str, what: str) -> list[tuple[str, yaml.Node]]:
    """The (key, value node) pairs of a mapping with plain, unique text keys."""
    if not isinstance(node, yaml.MappingNode):
        raise ParamsFileError(f"{where}, line {_line(node)}: {what} must be a mapping")
    pairs: list[tuple[str, yaml.Node]] = []
    seen: dict[str, int] = {}
    for key, value in node.value:
        if not isinstance(key, yaml.ScalarNode) or key.value == "":
            raise ParamsFileError(f"{where}, line {_line(key)}: a key in {what} is not a name")
        name = str(key.value)
        if name in seen:
            raise ParamsFileError(
                f"{where}, line {_line(key)}: {name!r} is given twice in {what} (first on "
                f"line {seen[name]})"
            )
        seen[name] = _line(key)
        pairs.append((name, value))
    return pairs


def _parameters(node: yaml.Node, where: str, prefix: str, out: dict[str, Any]) -> None:
    """Flatten ``ros__parameters`` into {name: value}; nested mappings give dotted names."""
    for name, value in _mapping(node, where, prefix or "ros__parameters"):
        full = f"{prefix}.{name}" if prefix else name
        if isinstance(value, yaml.MappingNode):
            _parameters(value, where, full, out)
        else:
            out[full] = _parameter(value, where, full)


def params_sections(text: str, where: str = "params file") -> list[tuple[str, dict[str, Any]]]:
    """The sections of a params file's text, in file order: (node key, {parameter: value}).

    A key keeps what rcl's matching needs: a bare node name stays bare, an absolute or
    nested one is absolute (``/car2/road_profile_node``), the wildcard is ``/**``.

    Raises:
        ParamsFileError: not YAML; anchors, aliases or tags; a duplicate key; not the
            ``node: ros__parameters: {...}`` layout; a value of no ROS parameter type.
    """
    root = _compose(text, where)
    if not isinstance(root, yaml.MappingNode):
        raise ParamsFileError(f"{where} must map node names to {ROS_PARAMETERS}")
    out: list[tuple[str, dict[str, Any]]] = []

    def walk(prefix: str, node: yaml.MappingNode, what: str) -> None:
        for key, section in _mapping(node, where, what):
            name = key.strip("/")
            if not prefix and "/" not in key:
                path = name  # a bare node name
            else:
                path = (f"{prefix}/{name}" if name else prefix) or "/"
            pairs = dict(_mapping(section, where, path)) if _is_mapping(section) else {}
            if not pairs:
                raise ParamsFileError(f"{where}: section {path!r} has no {ROS_PARAMETERS} mapping")
            if ROS_PARAMETERS not in pairs:
                walk(path if path.startswith("/") else "/" + path, section, path)
                continue
            params: dict[str, Any] = {}
            body = pairs[ROS_PARAMETERS]
            if not (isinstance(body, yaml.ScalarNode) and body.value == "" and not body.style):
                _parameters(body, where, "", params)
            out.append((path, params))

    walk("", root, "the file")
    return out


def _is_mapping(node: yaml.Node) -> bool:
    return isinstance(node, yaml.MappingNode)


def parse_params_text(text: str, where: str = "params file") -> dict[str, dict[str, Any]]:
    """Parse a params file's text into {node or wildcard: {param: value}} by rcl's rules.

    The node keys lose their leading ``/`` (``/car2/road_profile_node`` is
    ``car2/road_profile_node``); see :func:`params_sections` for the keys as written.

    Raises:
        ParamsFileError: as :func:`params_sections`.
    """
    out: dict[str, dict[str, Any]] = {}
    for key, params in params_sections(text, where):
        out.setdefault(key if key == WILDCARD else key.lstrip("/"), {}).update(params)
    return out


def read_sections(path: str | os.PathLike[str]) -> list[tuple[str, dict[str, Any]]]:
    """Read one params file's sections (:func:`params_sections`).

    Raises:
        ParamsFileError: as :func:`read_params_file`.
    """
    p = Path(path)
    return params_sections(read_text_file(p), f"params file {p}")


def read_params_file(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Read one params file into {node or wildcard: {param: value}}.

    Raises:
        ParamsFileError: the file is missing, not a regular UTF-8 file, larger than
            :data:`MAX_PARAMS_FILE_BYTES`, or not a valid params file
            (:func:`parse_params_text`).
    """
    p = Path(path)
    return parse_params_text(read_text_file(p), f"params file {p}")


def parse_value(text: str, where: str) -> Any:
    """One parameter value written as in a params file (``1e5``, ``[0.0, 500.0]``, ``C``).

    Raises:
        ParamsFileError: not YAML, or a value of no ROS parameter type.
    """
    node = _compose(text, where)
    if node is None:
        raise ParamsFileError(f"{where} has no value")
    return _parameter(node, where, "the value")


class _Dumper(yaml.SafeDumper):
    """Writes a string that rcl would read as another type (``y``, ``1e5``) quoted."""

    def represent_str(self, data: str) -> yaml.ScalarNode:
        node = super().represent_str(data)
        if node.style is None and _scalar(yaml.ScalarNode("tag:yaml.org,2002:str", data)) != data:
            node.style = "'"
        return node


_Dumper.add_representer(str, _Dumper.represent_str)


def write_params_file(
    path: str | os.PathLike[str], sections: Mapping[str, Mapping[str, Any]], header: str = ""
) -> Path:
    """Write {node: {param: value}} as a ROS 2 params file (rcl reads back the same values).

    ``header`` goes first, each of its lines as a ``#`` comment.

    Raises:
        ParamsFileError: a value rcl cannot read back (a subnormal double).
        OSError: the file cannot be written.
    """
    for node, values in sections.items():
        for name, value in values.items():
            for v in value if isinstance(value, list) else [value]:
                if isinstance(v, float) and v != 0.0 and abs(v) < sys.float_info.min:
                    raise ParamsFileError(
                        f"{node}.{name} = {v!r} is a subnormal double: rcl's strtod reads it "
                        "as out of range and keeps the text"
                    )
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = {node: {"ros__parameters": dict(values)} for node, values in sections.items() if values}
    comment = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    p.write_text(comment + yaml.dump(doc, Dumper=_Dumper, sort_keys=True), encoding="utf-8")
    return p
