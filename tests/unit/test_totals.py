"""RunTotals: the one computation of a run's totals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from regen_graph.totals import RunTotals


def test_totals_of_two_blocks() -> None:
    t = RunTotals(block_s=0.05)
    assert math.isnan(t.final_soc) and t.final_mode == "" and t.mean_harvested_power_w == 0.0
    t.add_state(np.array([1.0, 3.0]), np.array([0.5, 0.5]))
    t.add_state(np.array([-2.0, 2.0]), np.array([0.0, 1.0]))
    for p in (10.0, -4.0):
        t.add_converter(p)
    for m in ("regenerative", "regenerative", "active", "regenerative"):
        t.add_mode(m)
    t.add_soc(0.71)
    assert t.mean_damper_power_w == pytest.approx(1.0)
    assert t.rms_damper_power_w == pytest.approx(math.sqrt((1 + 9 + 4 + 4) / 4))
    assert t.mean_actuator_power_w == pytest.approx(0.5)
    assert t.battery_energy_j == pytest.approx(0.3)
    assert t.mean_harvested_power_w == pytest.approx(3.0)
    assert t.sim_time_s == pytest.approx(0.1)
    assert (t.mode_changes, t.final_mode, t.final_soc) == (2, "regenerative", 0.71)
    d = t.as_dict()
    assert d["blocks"] == 2 and d["state_samples"] == 4 and d["mode_changes"] == 2
