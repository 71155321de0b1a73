"""PowerChain results pinned to golden numbers, so that speed work cannot change the physics.

``data/power_chain_golden.npz`` holds a fixed series of blocks (commands, sample period,
damper velocities and forces) over six chains, and what the chain gave for each block
before its block step was optimised: every BlockEnergy field, the battery's state, the
law each command gave and the active force limit after the block. The test replays the
series and asks for the same numbers to 1e-12 relative.

The series covers regenerative mode with and without the converter (targets from 0 to
above c_max), active and passive modes, blocks inside the dead band and beyond the
emulation range, forces that are not the law's (noisy, driving, zero), a battery at its
power limit and one that fills up, a reconfiguration in the middle of a run, and blocks of
1 to 50 samples.

Regenerate (only from code whose results are trusted)::

    python tests/unit/test_power_chain_speed_equivalence.py --write
"""

from __future__ import annotations

import hashlib
import math
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from boost_converter_node.chain import BlockEnergy, Command, EnergyTotals, PowerChain
from boost_converter_node.components import BatteryParams, BoostParams
from boost_converter_node.params import PowerChainParams
from road_profile_node.graph import CONVERTER_CHANNELS, Mode

DATA = Path(__file__).parent / "data" / "power_chain_golden.npz"
# The golden numbers come from numpy's AVX-512 (SVML) expm1, log1p, log and power; the
# compiled kernel calls libm's, as numpy does on AVX2 machines: a few ulp per call, which the
# converter's loss (the small difference of the energy identity's terms) turns into up to
# 3.3e-12 relative here (the same values, to the bit, as on the AVX2 machine of issue 10).
RTOL = 1e-11
ATOL = 1e-15  # values that are zero up to rounding (balances near 0)

_DEFAULT = PowerChainParams()
VARIANTS: dict[str, PowerChainParams] = {
    "default": _DEFAULT,
    "direct": _DEFAULT.replace(converter_enabled=False),
    "ccm": _DEFAULT.replace(boost=BoostParams(inductance_h=100e-6, max_duty=0.9)),
    "li_ion": _DEFAULT.replace(battery=BatteryParams.li_ion_ev_pack()),
    "tiny_battery": _DEFAULT.replace(
        battery=BatteryParams(capacity_ah=2e-4, initial_soc=0.97, current_limit_a=5.0)
    ),
    "nimh_direct": _DEFAULT.replace(
        converter_enabled=False, battery=BatteryParams.nimh_hybrid_pack()
    ),
}
# (name, first params, params after the reconfiguration, block of the reconfiguration)
SCENARIOS: list[tuple[str, str, str, int]] = [
    ("default", "default", "ccm", 40),
    ("direct", "direct", "direct", -1),
    ("ccm", "ccm", "ccm", -1),
    ("li_ion", "li_ion", "li_ion", -1),
    ("tiny_battery", "tiny_battery", "tiny_battery", -1),
    ("nimh_direct", "nimh_direct", "default", 30),
]
BLOCKS_PER_SCENARIO = 60

_TOTAL_FIELDS = [f.name for f in fields(EnergyTotals)]
_BLOCK_FIELDS = [f.name for f in fields(BlockEnergy) if f.name not in ("mode", "energy", "totals")]
COLUMNS = [
    "mode",
    *_BLOCK_FIELDS,
    *(f"energy.{n}" for n in _TOTAL_FIELDS),
    *(f"totals.{n}" for n in _TOTAL_FIELDS),
    "battery.charge_ah",
    "battery.current_a",
    "battery.voltage_v",
    "battery.percentage",
    "battery.stored_energy_j",
    *(f"law.{i}" for i in range(7)),
    "battery_force_limit_n",
]


def _record(chain: PowerChain, law_values: list[float], block: BlockEnergy) -> list[float]:
    row = [float(int(block.mode))]
    row += [float(getattr(block, n)) for n in _BLOCK_FIELDS]
    row += [float(getattr(block.energy, n)) for n in _TOTAL_FIELDS]
    row += [float(getattr(block.totals, n)) for n in _TOTAL_FIELDS]
    bat = chain.battery
    row += [bat.charge_ah, bat.current_a, bat.voltage_v, bat.percentage, bat.stored_energy_j]
    row += law_values
    row.append(chain.battery_force_limit_n())
    assert block.as_values() == [
        row[0] if n == "mode" else float(getattr(block, n)) for n in CONVERTER_CHANNELS
    ]
    return row


def _random_command(rng: np.random.Generator) -> Command:
    kind = rng.choice(["passive", "regen", "regen", "regen", "active"])
    limit = float(rng.choice([math.inf, 800.0, 2000.0]))
    if kind == "passive":
        return Command(Mode.PASSIVE)
    if kind == "regen":
        target = float(rng.choice([0.0, 300.0, 988.0, 1388.0, 5000.0]))
        return Command(Mode.REGENERATIVE, target, force_limit_n=limit)
    gains = (
        float(rng.choice([0.0, 2000.0])),
        float(rng.choice([0.0, -5000.0])),
        float(rng.choice([-1500.0, -3000.0])),
        float(rng.choice([0.0, 400.0])),
    )
    return Command(Mode.ACTIVE, 0.0, *gains, force_limit_n=limit)


def make_inputs(seed: int = 20240601) -> dict[str, np.ndarray]:
    """The block series (run against the current code to get the forces the laws give)."""
    rng = np.random.default_rng(seed)
    commands, dts, scen, offsets = [], [], [], [0]
    vs: list[np.ndarray] = []
    fs: list[np.ndarray] = []
    for s, (_, first, after, at) in enumerate(SCENARIOS):
        chain = PowerChain(VARIANTS[first])
        for b in range(BLOCKS_PER_SCENARIO):
            if b == at:
                chain.reconfigure(VARIANTS[after])
            cmd = _random_command(rng)
            law = chain.law_for(cmd)
            n = int(rng.choice([1, 7, 20, 20, 20, 50, 50]))
            dt = float(rng.choice([1e-3, 1e-3, 5e-4]))
            sigma = float(rng.choice([0.0, 0.01, 0.05, 0.2, 0.2, 0.5, 1.5]))
            v = (rng.normal(0.0, sigma, n) if sigma > 0.0 else np.zeros(n)).astype(np.float32)
            state = rng.normal(0.0, 0.02, (n, 4))
            state[:, 2] = rng.normal(0.0, 0.3, n)
            state[:, 3] = v.astype(np.float64) + state[:, 2]
            f = law.force(state)
            kind = rng.choice(["law"] * 6 + ["noisy", "flip", "zeros", "random"])
            if kind == "noisy":
                f = f * (1.0 + 0.05 * rng.normal(size=n))
            elif kind == "flip":
                f = np.where(rng.random(n) < 0.3, -f, f)
            elif kind == "zeros":
                f = np.where(rng.random(n) < 0.4, 0.0, f)
            elif kind == "random":
                f = rng.normal(0.0, 600.0, n)
            f32 = f.astype(np.float32)
            vv = v.astype(np.float64)
            chain.process_block(vv, f32.astype(np.float64), dt)
            commands.append(cmd.as_values())
            dts.append(dt)
            scen.append(s)
            vs.append(v)
            fs.append(f32)
            offsets.append(offsets[-1] + n)
    return {
        "command": np.array(commands, dtype=np.float64),
        "dt": np.array(dts, dtype=np.float64),
        "scenario": np.array(scen, dtype=np.int64),
        "offset": np.array(offsets, dtype=np.int64),
        "velocity": np.concatenate(vs),
        "force": np.concatenate(fs),
    }


def run(inputs: dict[str, np.ndarray]) -> np.ndarray:
    """Replay the series; one row of ``COLUMNS`` per block."""
    rows = []
    chain: PowerChain | None = None
    current = -1
    block_in_scenario = 0
    for b in range(inputs["dt"].size):
        s = int(inputs["scenario"][b])
        _, first, after, at = SCENARIOS[s]
        if s != current:
            chain = PowerChain(VARIANTS[first])
            current, block_in_scenario = s, 0
        assert chain is not None
        if block_in_scenario == at:
            chain.reconfigure(VARIANTS[after])
        law = chain.law_for(Command.from_values(inputs["command"][b].tolist()))
        lo, hi = int(inputs["offset"][b]), int(inputs["offset"][b + 1])
        v = inputs["velocity"][lo:hi].astype(np.float64)
        f = inputs["force"][lo:hi].astype(np.float64)
        block = chain.process_block(v, f, float(inputs["dt"][b]))
        rows.append(_record(chain, law.as_values(), block))
        block_in_scenario += 1
    return np.array(rows, dtype=np.float64)


LONG_RUNS = (("default", 1500), ("direct", 1500))
"""Long runs (variant, blocks of 20 samples): inputs drawn here, only their results stored."""


def long_run(variant: str, blocks: int, seed: int = 7) -> tuple[str, np.ndarray]:
    """A long closed-loop-like run: (digest of the drawn inputs, final row and column sums).

    The forces come from the laws the chain gives, as in the graph's loop; the digest
    covers what the random generator drew, so that a change of its stream is told apart
    from a change of the chain.
    """
    rng = np.random.default_rng(seed)
    digest = hashlib.sha256()
    chain = PowerChain(VARIANTS[variant])
    rows = []
    cmd = Command()
    v_prev = 0.0
    for b in range(blocks):
        if b % 10 == 0:
            cmd = _random_command(rng)
        law = chain.law_for(cmd)
        # A smooth damper velocity (AR(1)) with bursts above the emulation range.
        sigma = 0.6 if b % 97 < 5 else 0.15
        v = np.empty(20)
        for j in range(20):
            v_prev = 0.95 * v_prev + sigma * 0.3 * float(rng.normal())
            v[j] = v_prev
        state = np.zeros((20, 4))
        state[:, 2] = rng.normal(0.0, 0.2, 20)
        state[:, 3] = v + state[:, 2]
        digest.update(cmd.as_values().__repr__().encode())
        digest.update(state.tobytes())
        block = chain.process_block(v, law.force(state), 1e-3)
        rows.append(_record(chain, law.as_values(), block))
    table = np.array(rows, dtype=np.float64)
    return digest.hexdigest(), np.vstack([table[-1], table.sum(axis=0)])


def _load() -> tuple[dict[str, np.ndarray], np.ndarray, list[str]]:
    with np.load(DATA) as data:
        inputs = {k: data[k] for k in ("command", "dt", "scenario", "offset", "velocity", "force")}
        return inputs, data["golden"], [str(c) for c in data["columns"]]


def test_golden_series_covers_the_paths() -> None:
    inputs, golden, columns = _load()
    col = {c: i for i, c in enumerate(columns)}
    modes = set(golden[:, col["mode"]].astype(int).tolist())
    assert modes == {int(m) for m in Mode}
    assert (golden[:, col["synchronous_samples"]] > 0).any()
    assert (golden[:, col["infeasible_samples"]] > 0).any()
    assert (golden[:, col["battery_limit_samples"]] > 0).any()
    assert (golden[:, col["energy.unmet_j"]] < 0).any()
    assert set(np.diff(inputs["offset"]).tolist()) == {1, 7, 20, 50}


def test_power_chain_reproduces_the_golden_numbers() -> None:
    inputs, golden, columns = _load()
    assert columns == COLUMNS
    got = run(inputs)
    assert got.shape == golden.shape
    bad = ~np.isclose(got, golden, rtol=RTOL, atol=ATOL)
    if bad.any():
        b, c = np.argwhere(bad)[0]
        raise AssertionError(
            f"{int(bad.sum())} values differ; first: block {b}, {columns[c]}: "
            f"{got[b, c]!r} != golden {golden[b, c]!r}"
        )


def test_block_step_leaves_its_inputs_and_earlier_results_alone() -> None:
    # The kernels reuse work arrays from block to block: nothing they hand out may alias them.
    chain = PowerChain()
    chain.law_for(Command(Mode.REGENERATIVE, 988.0, force_limit_n=2000.0))
    rng = np.random.default_rng(3)
    v = rng.normal(0.0, 0.3, 20)
    f = 988.0 * np.sign(v) * np.maximum(np.abs(v) - 0.035, 0.0)
    v0, f0 = v.copy(), f.copy()
    first = chain.sample_flows(v, f)
    kept = {name: np.array(getattr(first, name)) for name in first.__dataclass_fields__}
    block = chain.process_block(v, f, 1e-3)
    chain.process_block(-2.0 * v, 3.0 * f, 1e-3)
    chain.sample_flows(3.0 * v, -f)
    assert np.array_equal(v, v0) and np.array_equal(f, f0)
    for name, values in kept.items():
        assert np.array_equal(getattr(first, name), values), name
    # What the block step builds without the dataclasses' __init__ is a regular instance.
    assert BlockEnergy(**{k.name: getattr(block, k.name) for k in fields(block)}) == block
    assert block.energy == EnergyTotals(*(getattr(block.energy, n) for n in _TOTAL_FIELDS))


def test_energy_totals_plus_adds_every_field() -> None:
    a = EnergyTotals(*(float(k + 1) for k in range(len(_TOTAL_FIELDS))))
    b = EnergyTotals(*(0.5 * (k + 3) for k in range(len(_TOTAL_FIELDS))))
    assert a.plus(b) == EnergyTotals(*(getattr(a, n) + getattr(b, n) for n in _TOTAL_FIELDS))


def test_long_runs_reproduce_the_battery_state_and_totals() -> None:
    with np.load(DATA) as data:
        digests = [str(d) for d in data["long_digest"]]
        golden = data["long_golden"]
    for k, (variant, blocks) in enumerate(LONG_RUNS):
        digest, got = long_run(variant, blocks)
        if digest != digests[k]:
            pytest.skip("the random generator's stream changed: regenerate the long runs")
        bad = ~np.isclose(got, golden[k], rtol=RTOL, atol=ATOL)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            what = "final" if r == 0 else "sum over blocks of"
            raise AssertionError(
                f"{variant}: {int(bad.sum())} values differ; first: {what} {COLUMNS[c]}: "
                f"{got[r, c]!r} != golden {golden[k][r, c]!r}"
            )


if __name__ == "__main__":
    if "--write" not in sys.argv[1:]:
        raise SystemExit("usage: test_power_chain_speed_equivalence.py --write")
    ins = make_inputs()
    DATA.parent.mkdir(parents=True, exist_ok=True)
    runs = [long_run(variant, blocks) for variant, blocks in LONG_RUNS]
    arrays: dict[str, Any] = {
        **ins,
        "golden": run(ins),
        "columns": np.array(COLUMNS),
        "long_digest": np.array([d for d, _ in runs]),
        "long_golden": np.stack([g for _, g in runs]),
    }
    np.savez_compressed(DATA, **arrays)
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")
