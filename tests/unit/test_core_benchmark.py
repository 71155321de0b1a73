"""``benchmark core``: both kernels in one process, the goals, and the history it appends."""

from __future__ import annotations

from pathlib import Path

import pytest

from regen_suspension import bench_core, warm_kernels


def test_core_benchmark_reports_both_kernels_and_appends_its_history(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    history = tmp_path / "benchmarks.md"
    for _ in range(2):
        out = bench_core.run(repeats=1, duration_s=3.0, history=history)
    text = capsys.readouterr().out
    assert "default scenario (3 s, 50-sample blocks)" in text and "ratio" in text
    assert "Goal on the default scenario: >= 1040x real time" in text
    assert "where a block of the compiled default scenario" in text
    for key in ("default", "switching", "control_cell"):
        row = out[key]
        assert row["compiled_rtf"] > 0.0 and row["reference_rtf"] > 0.0  # (no speed asserted)
        assert row["max_rel_difference"] < 1e-12
    lines = history.read_text().splitlines()
    assert lines[0] == "# Benchmark history"
    rows = [line for line in lines if line.startswith("| 20")]
    assert len(rows) == 6  # three cases, twice
    assert all(line.count("|") == 11 for line in rows)


def test_the_stage_split_replays_each_stage_and_puts_everything_back() -> None:
    """Each stage's step replayed (the run still completes with the recorded outputs), each
    kernel timed, and every method and kernel restored afterwards."""
    steps = bench_core._stage_steps()
    kernels = bench_core._kernels()
    before = [getattr(cls, name) for _, cls, name in steps]
    kernel_before = {k: getattr(m, n) for k, (m, n) in kernels.items()}
    scenario = bench_core.default_scenario(2.0)
    rows = bench_core.stage_split(scenario, repeats=1)
    assert [r["stage"] for r in rows[:-1]] == [label for label, _, _ in steps]
    assert rows[-1]["step_us"] > 0.0
    for r in rows[:-1]:
        assert (r["kernel_us"] is None) == (r["stage"] not in kernels)
        if r["kernel_us"] is not None:
            assert 0.0 < r["kernel_us"] < rows[-1]["step_us"], r
    assert [getattr(cls, name) for _, cls, name in steps] == before
    assert {k: getattr(m, n) for k, (m, n) in kernels.items()} == kernel_before


def test_the_warm_up_calls_every_kernel(capsys: pytest.CaptureFixture[str]) -> None:
    assert warm_kernels.main([]) == 0
