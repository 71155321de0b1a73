"""docs/parameters.md is generated from the nodes' declarations and must not drift."""

from __future__ import annotations

from pathlib import Path


def test_parameters_doc_matches_the_declarations(repo_root: Path) -> None:
    from regen_suspension.params import parameters_markdown

    doc = (repo_root / "docs" / "parameters.md").read_text(encoding="utf-8")
    hint = "regenerate: python -m regen_suspension.params > docs/parameters.md"
    assert doc == parameters_markdown(), hint
