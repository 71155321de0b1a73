"""docs/results/benchmarks.md is written by the benchmarks, one section each (issue 12)."""

from __future__ import annotations

from pathlib import Path

import pytest

from regen_suspension import bench_bag, bench_history, bench_road, benchmark


def test_runs_append_to_their_own_sections(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """(A run's rows share their date and code: each append here is another commit.)"""
    codes = iter(("c1", "c2", "c3"))
    monkeypatch.setattr(bench_history, "code_version", lambda: next(codes))
    path = tmp_path / "benchmarks.md"
    bench_history.append(path, "core", "Core rows.", ("case", "RTF"), [["a", "1"], ["b", "2"]])
    bench_history.append(path, "bag", "Bag rows.", ("us/msg",), [["9.1"]])
    bench_history.append(
        path, "core", "ignored: the section exists", ("case", "RTF"), [["a", "3"]]
    )
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# Benchmark history\n")
    assert text.count("## core") == 1 and text.count("Core rows.") == 1
    assert "ignored" not in text
    core = text[text.index("## core") : text.index("## bag")]
    assert [line.split("|")[-2].strip() for line in core.splitlines() if "| 20" in line] == [
        "1",
        "2",
        "3",
    ]
    header = next(line for line in core.splitlines() if line.startswith("| date"))
    assert header.count("|") == 7  # date, code, machine, load and the two columns
    assert [r["RTF"] for r in bench_history.latest(path, "core")] == ["3"]
    assert [r["code"] for r in bench_history.latest(path, "core")] == ["c3"]
    assert bench_history.latest(path, "bag")[0]["us/msg"] == "9.1"
    assert bench_history.latest(path, "graph") == []


@pytest.mark.parametrize(
    "module, result",
    [
        (bench_bag, lambda: bench_bag.run(n_messages=2_000, rounds=1)),
        (bench_road, lambda: bench_road.run(n_samples=20_000, n_components=500)),
    ],
)
def test_a_benchmark_row_fills_its_columns(module, result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    rows = module.history_rows(result())
    assert rows and all(len(r) == len(module.HISTORY_COLUMNS) for r in rows)
    path = tmp_path / "h.md"
    bench_history.append(path, "x", module.HISTORY_DESCRIPTION, module.HISTORY_COLUMNS, rows)
    latest = bench_history.latest(path, "x")
    assert [list(r.values())[4:] for r in latest] == rows


def test_the_command_appends_unless_told_not_to(tmp_path: Path) -> None:
    path = tmp_path / "benchmarks.md"
    assert benchmark.main(["bag", "--history", "-"]) == 0
    assert not path.exists()
    assert benchmark.main(["bag", "--history", str(path)]) == 0
    assert len(bench_history.latest(path, "bag")) == 1
