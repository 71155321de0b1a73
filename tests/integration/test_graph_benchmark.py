"""The graph benchmark runs end to end (short), as the README tells users to run it."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros


def test_graph_benchmark_reports_every_configuration_and_the_reference(
    install_dir: Path, tmp_path: Path
) -> None:
    exe = install_dir / "regen_suspension" / "lib" / "regen_suspension" / "benchmark"
    out = tmp_path / "bench.json"
    history = tmp_path / "benchmarks.md"  # (not the repository's docs/results/benchmarks.md)
    res = subprocess.run(
        [
            str(exe),
            "graph",
            "--duration",
            "2",
            "--runs",
            "1",
            "--json",
            str(out),
            "--history",
            str(history),
        ],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    g = json.loads(out.read_text())["graph"]
    for key in (
        "composed_rtf",
        "composed_single_rtf",
        "multi_process_rtf",
        "composed_paced_rtf",
        "composed_record_rtf",
        "composed_record_inline_rtf",
        "composed_record_subscribed_rtf",
        "multi_process_record_rtf",
        "closed_loop_rtf",
    ):
        assert g[key] > 0, key
    for key in (
        "composed_dropped",
        "composed_single_dropped",
        "multi_process_dropped",
        "composed_paced_dropped",
        "composed_record_dropped",
        "composed_record_inline_dropped",
        "composed_record_subscribed_dropped",
        "multi_process_record_dropped",
    ):
        assert g[key] == 0, key
    ratio = g["composed_record_rtf"] / g["composed_rtf"]
    assert g["record_ratio"] == pytest.approx(ratio)
    ratio = g["composed_record_inline_rtf"] / g["composed_rtf"]
    assert g["record_inline_ratio"] == pytest.approx(ratio)
    ratio = g["composed_record_subscribed_rtf"] / g["composed_rtf"]
    assert g["record_subscribed_ratio"] == pytest.approx(ratio)
    ratio = g["multi_process_record_rtf"] / g["multi_process_rtf"]
    assert g["multi_record_ratio"] == pytest.approx(ratio)
    assert abs(g["composed_paced_rtf"] - 1.0) < 0.2
    for key in ("composed", "multi_process"):
        assert g[f"{key}_fraction_of_reference"] == pytest.approx(
            g[f"{key}_rtf"] / g["closed_loop_rtf"]
        )
    assert "median with / without" in res.stdout and "reference closed loop" in res.stdout
    assert "## graph" in history.read_text()
