"""The reference circuits A, B, A-battery, B-battery: the switched model against ngspice.

ngspice (the Debian package) runs the same netlists in batch mode; the model's averages
must agree within 3 %, with both value sets (the calibrated fit and the values before
it). A missing ngspice fails the test: ./test.sh installs it.
"""

from __future__ import annotations

import shutil

import pytest

from boost_converter_node.ngspice import parse_wrdata
from boost_converter_node.reference import (
    CIRCUIT_NAMES,
    VALUE_SETS,
    ngspice_reference,
    simulate_reference,
)


@pytest.fixture(scope="module")
def ngspice() -> str:
    exe = shutil.which("ngspice")
    if exe is None:
        pytest.fail(
            "ngspice is not installed: ./test.sh installs it (apt-get install ngspice), "
            "or install it by hand"
        )
    return exe


@pytest.mark.parametrize("value_set_name", list(VALUE_SETS))
@pytest.mark.parametrize("name", CIRCUIT_NAMES)
def test_model_agrees_with_ngspice_within_3_percent(
    ngspice: str, name: str, value_set_name: str
) -> None:
    # calibrated: the fitted point (22 µF filter, 12 mH boost; B-battery freewheels)
    values = VALUE_SETS[value_set_name]
    model = simulate_reference(name, values)
    spice = ngspice_reference(name, values)
    for key in ("v_rect_v", "v_out_v", "load_power_w", "battery_power_w", "source_power_w"):
        a, b = getattr(model, key), getattr(spice, key)
        if abs(b) < 1e-6:  # A-battery carries nothing; resistors store nothing
            assert abs(a) < 1e-6, f"{name} {key}: model {a!r}, ngspice {b!r}"
        else:
            assert a == pytest.approx(b, rel=0.03), f"{name} {key}: model {a}, ngspice {b}"
    if name == "B-battery":
        assert spice.battery_power_w > 1.0  # B charges the battery
    if name == "A-battery":
        assert spice.v_rect_v == pytest.approx(12.0, abs=1e-3)


def test_wrdata_tables_are_parsed_with_their_names() -> None:
    text = "time v(vr) i(vs)\n0 1 2\n1e-6 1.5 2.5\n1e-6 1.5 2.5\n2e-6 2 3\n"
    table = parse_wrdata(text)
    assert list(table) == ["time_s", "v(vr)", "i(vs)"]
    assert table["time_s"].tolist() == [0.0, 1e-6, 2e-6]  # the repeated point dropped
    assert table["i(vs)"].tolist() == [2.0, 2.5, 3.0]
