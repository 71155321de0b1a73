"""Hostile inputs shared by the unit, integration and end-to-end tests."""

from __future__ import annotations

import math

# Plain scalars as rcl_yaml_param_parser types them (get_value: bool words, strtol base
# 0, strtod, else a string); tests/integration/test_params_rcl.py holds these to rcl itself.
RCL_SCALARS: list[tuple[str, object]] = [
    ("1e5", 100000.0),  # PyYAML's YAML 1.1 reads a string
    ("1.0e-300", 1e-300),
    ("5", 5),
    ("+5", 5),
    ("-7", -7),
    ("010", 8),  # strtol base 0: octal
    ("08", 8.0),  # not octal: strtod
    ("0x1F", 31),
    ("0x1p3", 8.0),  # a hex float
    ("99999999999999999999", 1e20),  # beyond int64: strtod
    ("1e400", "1e400"),  # strtod overflows: a string
    ("1e-400", "1e-400"),  # underflows: a string
    (".inf", math.inf),
    ("-.inf", -math.inf),
    ("inf", math.inf),
    ("y", True),
    ("Y", True),
    ("yes", True),
    ("On", True),
    ("n", False),
    ("off", False),
    ("~", "~"),  # no null in rcl
    ("null", "null"),
    ("2020-01-01", "2020-01-01"),  # no dates
    ("1_000", "1_000"),  # no underscores in strtol/strtod
    ("C", "C"),
    ("'y'", "y"),  # quoted: always a string
    ('"5"', "5"),
]
