"""The README's figures and tables are those docs/results/ and the code hold (issue 12)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from regen_suspension import digest
from regen_suspension.closed_loop import ClosedLoopScenario, run_closed_loop

HINT = "regenerate: python -m regen_suspension.digest (from the repository root)"


def readme(repo_root: Path) -> str:
    return (repo_root / "README.md").read_text(encoding="utf-8")


def test_every_digest_block_of_the_readme_is_current(repo_root: Path) -> None:
    text = readme(repo_root)
    assert digest.update(text, repo_root / "docs" / "results") == text, HINT


def test_the_readme_holds_every_block(repo_root: Path) -> None:
    """A block dropped from the README would leave its figures to be typed by hand."""
    assert sorted(digest.blocks(readme(repo_root))) == sorted(digest.RENDERERS)


def test_a_changed_result_changes_its_block(repo_root: Path, tmp_path: Path) -> None:
    """The check bites: one figure moved in a results file makes the README out of date."""
    results = tmp_path / "results"
    shutil.copytree(repo_root / "docs" / "results", results)
    text = readme(repo_root)
    harvest = results / "harvest" / "harvest.csv"
    rows = harvest.read_text(encoding="utf-8").splitlines()
    rows[1] = rows[1].replace(rows[1].split(",")[5], "2.5", 1)
    harvest.write_text("\n".join(rows) + "\n", encoding="utf-8")
    assert digest.update(text, results) != text
    summary = results / "default" / "summary.json"
    s = json.loads(summary.read_text(encoding="utf-8"))
    s["final_soc"] += 0.001
    summary.write_text(json.dumps(s), encoding="utf-8")
    assert (
        digest.main(
            ["--readme", str(repo_root / "README.md"), "--results", str(results), "--check"]
        )
        == 1
    )


def test_a_missing_result_is_named(tmp_path: Path) -> None:
    with pytest.raises(digest.DigestError, match=r"harvest\.csv"):
        digest.harvest(tmp_path)
    (tmp_path / "README.md").write_text("<!-- digest:nope -->\nx\n<!-- /digest:nope -->\n")
    with pytest.raises(SystemExit):
        digest.main(["--readme", str(tmp_path / "README.md"), "--results", str(tmp_path)])


def test_the_stored_main_job_is_what_the_default_scenario_gives(repo_root: Path) -> None:
    """docs/results/default is the default scenario's run (the graph gives the reference
    loop's streams, tested elsewhere); its physics is reproduced here to the numerics'
    cross-CPU error, not to the bit."""
    stored = json.loads((repo_root / "docs/results/default/summary.json").read_text())
    run = run_closed_loop(ClosedLoopScenario())
    assert stored["sim_time_s"] == pytest.approx(run.duration_s)
    for key in (
        "mean_damper_power_w",
        "rms_damper_power_w",
        "mean_actuator_power_w",
        "mean_harvested_power_w",
        "battery_energy_j",
    ):
        assert stored[key] == pytest.approx(getattr(run, key), rel=1e-9), key
    assert stored["final_soc"] == pytest.approx(run.final_soc, rel=1e-6)  # float32 on the wire
    assert stored["mode_changes"] == run.mode_switches


def test_the_readme_states_no_number_of_a_study_outside_its_blocks(repo_root: Path) -> None:
    """Outside the generated blocks, the README's results section quotes no watt figure
    typed by hand (those belong to a block, from the file a command wrote)."""
    text = readme(repo_root)
    section = text[text.index("## Results") :]
    section = re.sub(r"<!-- digest:([a-z-]+) -->.*?<!-- /digest:\1 -->", "", section, flags=re.S)
    assert not re.findall(r"\d+(?:\.\d+)? W\b", section)
