"""``study control``: the grid, the CSV's exact layout, the markdown, the plot, bad arguments."""

from __future__ import annotations

import csv
import itertools
import math
from pathlib import Path

import pytest

from regen_suspension.study.cli import build_parser, main
from regen_suspension.study.control import CSV_COLUMNS, StudyArgumentError, _cases


def test_short_study_writes_every_row(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code = main(
        ["control", "--out", str(out), "--duration", "3", "--settle", "1", "--workers", "2"]
    )
    assert code == 0
    with (out / "control.csv").open(encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [dict(zip(header, r, strict=True)) for r in reader]
    assert tuple(header) == CSV_COLUMNS
    assert len(rows) == 4 * 5 * 3
    keys = {(r["strategy"], r["class"], float(r["speed_kmh"])) for r in rows}
    assert keys == {
        (s, c, v)
        for s in ("passive", "regen", "active", "adaptive")
        for c in "ABCDE"
        for v in (30.0, 60.0, 100.0)
    }
    for r in rows:
        for col in CSV_COLUMNS[3:]:
            assert math.isfinite(float(r[col])), (r, col)
        assert float(r["travel_peak_m"]) >= float(r["travel_rms_m"]) > 0.0
        if r["strategy"] == "passive":
            assert float(r["net_energy_j_per_km"]) == 0.0
        if r["strategy"] == "regen":
            assert float(r["net_energy_j_per_km"]) > 0.0
    by = {(r["strategy"], r["class"], r["speed_kmh"]): r for r in rows}
    # 3 s is shorter than the roughness window: the adaptive controller is still in its
    # initial regenerative mode, on the same road, so it matches regen to the digit.
    for (s, c, v), r in by.items():
        if s == "adaptive":
            assert r == {**by[("regen", c, v)], "strategy": "adaptive"}
    # Rougher and faster means more energy and less comfort for the regenerative car.
    regen = [by[("regen", c, "60")] for c in "ABCDE"]
    assert all(
        float(a["aw_rms_mps2"]) < float(b["aw_rms_mps2"]) for a, b in itertools.pairwise(regen)
    )
    assert all(
        float(a["net_energy_j_per_km"]) < float(b["net_energy_j_per_km"])
        for a, b in itertools.pairwise(regen)
    )
    md = (out / "control.md").read_text(encoding="utf-8")
    assert "| strategy | class | speed (km/h) | net energy (J/km)" in md
    assert md.count("\n| adaptive |") == 15
    png = out / "control_comfort_vs_power.png"
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--classes", "A,Q"], "unknown road class"),
        (["--speeds", "30,fast"], "speeds must be numbers"),
        (["--speeds", "0"], "speeds must be > 0"),
        (["--strategies", "passive,sport"], "unknown strategy"),
        (["--duration", "-1"], "--duration"),
        (["--duration", "2", "--settle", "2"], "--settle"),
    ],
)
def test_bad_arguments(tmp_path: Path, argv: list[str], match: str) -> None:
    args = build_parser().parse_args(["control", "--out", str(tmp_path), *argv])
    with pytest.raises(StudyArgumentError, match=match):
        _cases(args)
    assert main(["control", "--out", str(tmp_path), *argv]) == 2
    assert not (tmp_path / "control.csv").exists()


def test_workers_below_one_are_refused_by_argparse(tmp_path: Path, capsys) -> None:
    # The engine's --workers option is typed (regen_suspension.cli.positive_count).
    with pytest.raises(SystemExit) as info:
        main(["control", "--out", str(tmp_path), "--workers", "0"])
    assert info.value.code == 2
    assert "argument --workers: '0': allowed a whole number >= 1" in capsys.readouterr().err
    assert not (tmp_path / "control.csv").exists()
