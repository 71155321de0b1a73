"""Params files read as rcl reads them, and every bad one refused in one line."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from hostile_inputs import RCL_SCALARS
from regen_suspension.params import (
    MAX_PARAMS_FILE_BYTES,
    ParamsFileError,
    parse_params_text,
    parse_value,
    read_params_file,
    write_params_file,
)


@pytest.mark.parametrize(("text", "value"), RCL_SCALARS)
def test_scalars_are_typed_as_rcl_types_them(text: str, value: object) -> None:
    got = parse_value(text, "test")
    assert type(got) is type(value) and got == value


def test_nan_is_a_double() -> None:
    assert math.isnan(parse_value(".nan", "test"))


def _write(tmp_path: Path, text: str | bytes, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def test_a_good_file_and_nested_names(tmp_path: Path) -> None:
    text = (
        "road_profile_node:\n"
        "  ros__parameters:\n"
        "    duration: 5.0\n"
        "    segment_starts: [0.0, 500.0]\n"
        "    segment_classes: [B, D]\n"
        "    group:\n"
        "      inner: 3\n"
        "/**:\n"
        "  ros__parameters: {}\n"
    )
    data = read_params_file(_write(tmp_path, text))
    assert data == {
        "road_profile_node": {
            "duration": 5.0,
            "segment_starts": [0.0, 500.0],
            "segment_classes": ["B", "D"],
            "group.inner": 3,
        },
        "/**": {},
    }


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"\xff\xfe bad", r"not UTF-8 text \(byte 0xff at offset 0\)"),
        ("a: &x\n  ros__parameters: {}\nb: *x\n", "anchors and aliases"),
        (
            "a: &a [x, x, x]\nb: &b [*a, *a, *a]\nc: &c [*b, *b, *b]\n"
            "n:\n  ros__parameters:\n    s: *c\n",
            "anchors and aliases",  # a billion-laughs nest: refused before any expansion
        ),
        ("n:\n  ros__parameters:\n    seed: !!python/object/apply:os.system [ls]\n", "tag"),
        ("n:\n  ros__parameters:\n    seed: 1\n    seed: 2\n", r"'seed' is given twice"),
        ("n:\n  ros__parameters:\n    s: [0, 1.5]\n", "mixes integer and double"),
        ("n:\n  ros__parameters:\n    s: [[1]]\n", "no nested lists"),
        ("n:\n  ros__parameters:\n    s:\n", "s has no value"),
        ("n:\n  ros__parameters:\n    ? [a]\n    : 1\n", "is not a name"),
        ("n:\n  ros__parameters:\n    s: [1, 2\n", r"not valid YAML, line 4, column 1"),
        ("n:\n  other: 1\n", "has no ros__parameters"),
        ("- a\n- b\n", "must map node names"),
        ("", "must map node names"),
        ("a: 1\n---\nb: 2\n", "not valid YAML"),
        ("\x00", "not valid YAML"),
    ],
)
def test_bad_files_are_refused_in_one_line(
    tmp_path: Path, content: str | bytes, match: str
) -> None:
    with pytest.raises(ParamsFileError, match=match) as err:
        read_params_file(_write(tmp_path, content))
    assert "\n" not in str(err.value)


def test_paths_that_are_not_a_params_file(tmp_path: Path) -> None:
    for path, match in (
        (tmp_path / "missing.yaml", "does not exist"),
        (tmp_path, "is a directory"),
        (Path("/dev/zero"), "not a regular file"),  # would never end
        (Path(""), "path is empty"),
    ):
        with pytest.raises(ParamsFileError, match=match):
            read_params_file(path)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    with pytest.raises(ParamsFileError, match="FIFO"):  # reading it would block
        read_params_file(fifo)
    big = _write(tmp_path, "#" * (MAX_PARAMS_FILE_BYTES + 1), "big.yaml")
    with pytest.raises(ParamsFileError, match="at most"):
        read_params_file(big)


def test_strings_rcl_would_read_as_other_types_are_written_quoted(tmp_path: Path) -> None:
    values = {
        "a": "y",
        "b": "1e5",
        "c": 1e5,
        "d": "C",
        "e": ["Y", "x"],
        "f": math.inf,
        "g": "0x10",
        "h": "null",
        "i": "",
        "j": 3,
        "k": True,
        "l": [0.0, 2.5],
    }
    path = write_params_file(tmp_path / "o.yaml", {"node": values})
    assert read_params_file(path) == {"node": values}


def test_a_value_parser_error_names_where() -> None:
    with pytest.raises(
        ParamsFileError, match=r"^--set 'x=\[1' is not valid YAML, line 1, column 3"
    ):
        parse_value("[1", "--set 'x=[1'")
    with pytest.raises(ParamsFileError, match="has no value"):
        parse_value("", "--set x=")
    assert parse_params_text("n:\n  ros__parameters:\n") == {"n": {}}
