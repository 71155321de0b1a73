"""The mode decision: every row of the table, the hysteresis of the levels and the dwell."""

from __future__ import annotations

import itertools
import re

import pytest

from harvest_controller import decision
from harvest_controller.decision import (
    BatteryBand,
    DecisionError,
    DecisionParams,
    ModeDecider,
    Preference,
    RoadLevel,
    classify_battery,
    classify_road,
    table_mode,
    table_row,
)
from regen_graph.contract import Mode

P = DecisionParams()

# (row, preferences, battery bands, road levels, mode): the table of the module docstring.
ROWS = [
    (
        1,
        [Preference.BATTERY_SAVING],
        [BatteryBand.LOW, BatteryBand.NORMAL],
        list(RoadLevel),
        Mode.REGENERATIVE,
    ),
    (2, [Preference.BATTERY_SAVING], [BatteryBand.FULL], list(RoadLevel), Mode.PASSIVE),
    (
        3,
        [Preference.COMFORT, Preference.HANDLING],
        [BatteryBand.LOW],
        list(RoadLevel),
        Mode.REGENERATIVE,
    ),
    (
        4,
        [Preference.COMFORT, Preference.HANDLING],
        [BatteryBand.NORMAL],
        [RoadLevel.UNKNOWN, RoadLevel.SMOOTH],
        Mode.REGENERATIVE,
    ),
    (
        5,
        [Preference.COMFORT, Preference.HANDLING],
        [BatteryBand.NORMAL],
        [RoadLevel.ROUGH],
        Mode.ACTIVE,
    ),
    (
        6,
        [Preference.COMFORT, Preference.HANDLING],
        [BatteryBand.FULL],
        list(RoadLevel),
        Mode.ACTIVE,
    ),
]


def _docstring_rows() -> list[tuple[int, str]]:
    doc = decision.__doc__ or ""
    rows = re.findall(r"^\| (\d) \| [^|]+\| [^|]+\| [^|]+\| (\w+) \|$", doc, re.MULTILINE)
    return [(int(n), m) for n, m in rows]


def test_rows_cover_every_case_exactly_once() -> None:
    seen = set()
    for _, prefs, bands, roads, _ in ROWS:
        for case in itertools.product(prefs, bands, roads):
            assert case not in seen
            seen.add(case)
    assert seen == set(itertools.product(Preference, BatteryBand, RoadLevel))


def test_the_docstring_table_is_the_tested_table() -> None:
    assert _docstring_rows() == [(row, mode.label) for row, *_, mode in ROWS]


@pytest.mark.parametrize("row", ROWS, ids=[f"row{r[0]}" for r in ROWS])
def test_table_row(row: tuple) -> None:
    number, prefs, bands, roads, mode = row
    for pref, band, road in itertools.product(prefs, bands, roads):
        assert table_mode(pref, band, road) is mode, (pref, band, road)
        assert table_row(pref, band, road) == number


@pytest.mark.parametrize("row", ROWS, ids=[f"row{r[0]}" for r in ROWS])
def test_each_row_through_the_stateful_decider(row: tuple) -> None:
    """Drive the decider with inputs that produce each row's levels and check its mode."""
    _, prefs, bands, roads, mode = row
    soc_of = {BatteryBand.LOW: 0.1, BatteryBand.NORMAL: 0.6, BatteryBand.FULL: 0.99}
    phi0_of = {
        RoadLevel.UNKNOWN: (1e-6, False),
        RoadLevel.SMOOTH: (4e-6, True),
        RoadLevel.ROUGH: (64e-6, True),
    }
    for pref, band, road in itertools.product(prefs, bands, roads):
        other = Mode.PASSIVE if mode is not Mode.PASSIVE else Mode.ACTIVE
        d = ModeDecider(DecisionParams(min_dwell_s=0.0), pref, initial_mode=other)
        phi0, valid = phi0_of[road]
        assert d.update(1.0, phi0, valid, soc_of[band]) is mode
        assert (d.battery, d.road) == (band, road)


def test_battery_band_hysteresis() -> None:
    assert classify_battery(0.95, None, P) is BatteryBand.FULL
    assert classify_battery(0.93, None, P) is BatteryBand.NORMAL
    assert classify_battery(0.93, BatteryBand.FULL, P) is BatteryBand.FULL
    assert classify_battery(0.899, BatteryBand.FULL, P) is BatteryBand.NORMAL
    assert classify_battery(0.20, None, P) is BatteryBand.LOW
    assert classify_battery(0.22, BatteryBand.LOW, P) is BatteryBand.LOW
    assert classify_battery(0.22, BatteryBand.NORMAL, P) is BatteryBand.NORMAL
    assert classify_battery(0.251, BatteryBand.LOW, P) is BatteryBand.NORMAL
    with pytest.raises(DecisionError, match="soc"):
        classify_battery(1.2, None, P)


def test_road_level_hysteresis() -> None:
    assert classify_road(1e-3, False, RoadLevel.ROUGH, P) is RoadLevel.UNKNOWN
    assert classify_road(20e-6, True, None, P) is RoadLevel.SMOOTH
    assert classify_road(32e-6, True, RoadLevel.SMOOTH, P) is RoadLevel.ROUGH
    assert classify_road(20e-6, True, RoadLevel.ROUGH, P) is RoadLevel.ROUGH
    assert classify_road(16e-6, True, RoadLevel.ROUGH, P) is RoadLevel.SMOOTH
    assert classify_road(31e-6, True, RoadLevel.SMOOTH, P) is RoadLevel.SMOOTH


def test_no_chatter_on_a_threshold() -> None:
    """Φ0 oscillating across rough_on: one switch to active, none back while above off."""
    d = ModeDecider(DecisionParams(min_dwell_s=0.0), Preference.COMFORT)
    modes = []
    for k in range(200):
        phi0 = 32e-6 * (1.1 if k % 2 else 0.9)
        modes.append(d.update(0.02 * k, phi0, True, 0.6))
    assert modes[0] is Mode.REGENERATIVE
    assert set(modes[1:]) == {Mode.ACTIVE}
    assert d.switches == 1


def test_soc_on_the_ceiling_does_not_chatter() -> None:
    d = ModeDecider(P, Preference.BATTERY_SAVING)
    modes = [d.update(0.02 * k, 4e-6, True, 0.95 + (0.01 if k % 2 else -0.01)) for k in range(100)]
    assert modes[0] is Mode.REGENERATIVE and set(modes[1:]) == {Mode.PASSIVE}
    assert d.switches == 1


def test_dwell_delays_road_driven_switches_only() -> None:
    d = ModeDecider(DecisionParams(min_dwell_s=2.0), Preference.COMFORT)
    assert d.update(0.0, 4e-6, True, 0.6) is Mode.REGENERATIVE
    # Rough road at t = 0.5 s: wait for the dwell (2 s after the start at 0 s).
    assert d.update(0.5, 64e-6, True, 0.6) is Mode.REGENERATIVE
    assert d.update(1.98, 64e-6, True, 0.6) is Mode.REGENERATIVE
    assert d.update(2.0, 64e-6, True, 0.6) is Mode.ACTIVE
    # Smooth again at once: held 2 s more.
    assert d.update(2.5, 4e-6, True, 0.6) is Mode.ACTIVE
    assert d.update(3.9, 4e-6, True, 0.6) is Mode.ACTIVE
    assert d.update(4.0, 4e-6, True, 0.6) is Mode.REGENERATIVE
    # Rough again 0.1 s after that switch: wait for the dwell again.
    assert d.update(4.1, 64e-6, True, 0.6) is Mode.REGENERATIVE
    assert d.update(6.1, 64e-6, True, 0.6) is Mode.ACTIVE
    # Battery below the floor forces regenerative at once, dwell or not.
    assert d.update(6.12, 64e-6, True, 0.19) is Mode.REGENERATIVE
    assert d.switches == 4


def test_preference_change_is_immediate() -> None:
    d = ModeDecider(DecisionParams(min_dwell_s=10.0), Preference.COMFORT)
    assert d.update(0.0, 64e-6, True, 0.99) is Mode.ACTIVE  # row 6 (forced from regen)
    d.set_preference("battery_saving")
    assert d.update(0.02, 64e-6, True, 0.99) is Mode.PASSIVE  # row 2, within the dwell
    d.set_preference(Preference.HANDLING)
    assert d.update(0.04, 64e-6, True, 0.99) is Mode.ACTIVE


def test_preference_labels() -> None:
    assert Preference.from_label(" Battery-Saving ") is Preference.BATTERY_SAVING
    with pytest.raises(DecisionError, match="allowed are battery_saving, comfort, handling"):
        Preference.from_label("sport")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"soc_ceiling": 1.5}, "soc_ceiling"),
        ({"soc_floor": 0.9}, "normal band"),
        ({"rough_off_phi0": 40e-6}, "hysteresis"),
        ({"rough_on_phi0": -1.0}, "rough_on_phi0"),
        ({"min_dwell_s": -1.0}, "min_dwell_s"),
    ],
)
def test_bad_params_are_rejected(kwargs: dict, match: str) -> None:
    with pytest.raises(DecisionError, match=match):
        DecisionParams(**kwargs)
