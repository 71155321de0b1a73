"""Figures of the design studies: harvest against comfort, and each parameter's effect."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from regen_suspension.study.report import save_figure

POWER_LABEL = "net harvested power, mix-weighted (W)"
COMFORT_LABEL = "ISO 2631-1 W_k RMS body acceleration (m/s²)"
HOLDING_LABEL = "RMS dynamic tyre load / static load"


def _finite(row: Mapping[str, Any], *keys: str) -> bool:
    return all(isinstance(row.get(k), float) and math.isfinite(row[k]) for k in keys)


def harvest_vs_comfort(
    path: Path,
    rows: Sequence[Mapping[str, Any]],
    title: str,
    front: Sequence[Mapping[str, Any]] = (),
    chosen: Mapping[str, Mapping[str, Any]] | None = None,
    others: Sequence[Mapping[str, Any]] = (),
) -> Path:
    """Net power (x) against W_k comfort (y), coloured by road holding (tyre-load RMS).

    Args:
        path: The PNG to write.
        rows: Designs with ``net_power_w``, ``aw_rms_mps2``, ``tyre_load_rms_rel``.
        title: The figure's title.
        front: Designs to draw as the Pareto front (larger, outlined, joined).
        chosen: {name: design} to label.
        others: Designs to draw as grey crosses (e.g. those that break a constraint).
    """
    keys = ("net_power_w", "aw_rms_mps2", "tyre_load_rms_rel")
    pts = [r for r in rows if _finite(r, *keys)]
    fig = Figure(figsize=(8.0, 5.5))
    ax = fig.add_subplot()
    grey = [r for r in others if _finite(r, *keys[:2])]
    if grey:
        ax.scatter(
            [r["net_power_w"] for r in grey],
            [r["aw_rms_mps2"] for r in grey],
            marker="x",
            color="0.6",
            label="breaks the travel constraint",
        )
    colour = [r["tyre_load_rms_rel"] for r in [*pts, *front]]
    lo, hi = (min(colour), max(colour)) if colour else (0.0, 1.0)
    sc = ax.scatter(
        [r["net_power_w"] for r in pts],
        [r["aw_rms_mps2"] for r in pts],
        c=[r["tyre_load_rms_rel"] for r in pts],
        cmap="viridis_r",
        vmin=lo,
        vmax=hi,
        s=22,
        alpha=0.8,
        label="designs",
    )
    fr = sorted((r for r in front if _finite(r, *keys)), key=lambda r: r["net_power_w"])
    if fr:
        ax.scatter(
            [r["net_power_w"] for r in fr],
            [r["aw_rms_mps2"] for r in fr],
            c=[r["tyre_load_rms_rel"] for r in fr],
            cmap="viridis_r",
            vmin=lo,
            vmax=hi,
            s=70,
            edgecolors="crimson",
            linewidths=1.5,
            label="Pareto front",
        )
    xs = [r["net_power_w"] for r in [*pts, *fr, *grey]]
    middle = 0.5 * (min(xs) + max(xs)) if xs else 0.0
    for name, r in (chosen or {}).items():
        if _finite(r, *keys[:2]):
            right = r["net_power_w"] > middle  # labelled towards the middle, inside the axes
            ax.annotate(
                name,
                (r["net_power_w"], r["aw_rms_mps2"]),
                xytext=(-6 if right else 6, 6),
                textcoords="offset points",
                ha="right" if right else "left",
                fontsize=8,
                color="crimson",
            )
    if pts or fr:
        fig.colorbar(sc, ax=ax, label=HOLDING_LABEL + " (lower holds the road better)")
    ax.set_xlabel(POWER_LABEL)
    ax.set_ylabel(COMFORT_LABEL)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if pts or fr or grey:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def parameter_effects(
    path: Path, rows: Sequence[Mapping[str, Any]], varied: Sequence[str]
) -> Path | None:
    """Net power and comfort against each varied numeric parameter (None if there is none)."""
    numeric = [
        name
        for name in varied
        if all(
            isinstance(r.get(name), (int, float)) and not isinstance(r.get(name), bool)
            for r in rows
        )
    ]
    pts = [r for r in rows if _finite(r, "net_power_w", "aw_rms_mps2")]
    if not numeric or not pts:
        return None
    fig = Figure(figsize=(4.0 * len(numeric), 6.0))
    for i, name in enumerate(numeric):
        top = fig.add_subplot(2, len(numeric), i + 1)
        bottom = fig.add_subplot(2, len(numeric), len(numeric) + i + 1, sharex=top)
        x = [float(r[name]) for r in pts]
        top.scatter(x, [r["net_power_w"] for r in pts], s=14, alpha=0.7)
        bottom.scatter(x, [r["aw_rms_mps2"] for r in pts], s=14, alpha=0.7, color="tab:orange")
        top.set_title(name, fontsize=9)
        bottom.set_xlabel(name.partition(".")[2])
        if i == 0:
            top.set_ylabel("net power (W)")
            bottom.set_ylabel("a_w RMS (m/s²)")
        top.grid(True, alpha=0.3)
        bottom.grid(True, alpha=0.3)
    fig.suptitle("Each varied parameter against net power and comfort (all designs)")
    fig.tight_layout()
    return save_figure(fig, path)
