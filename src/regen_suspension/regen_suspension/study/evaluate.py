"""One cell of a design study, as a worker runs it: the pure closed loop and its figures.

:func:`evaluate` is the task the engine sends to its workers. It builds the cell's
scenario from its node parameters through each package's own configuration
(:func:`~regen_suspension.closed_loop.scenario_from_params`), runs the closed loop (the
numerics of the graph, without ROS: no rclpy, no DDS in a worker) and returns the cell's
figures. A cell that fails, because a configuration refuses its parameters or because the
run diverges (a figure that is not finite) or raises, comes back as a failed outcome with
its error; it never raises, so one bad design does not stop a study.
"""

from __future__ import annotations

import math
import os
import socket
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from regen_suspension.closed_loop import ClosedLoopResult, run_closed_loop, scenario_from_params
from regen_suspension.study.spec import Cell

METRICS: tuple[str, ...] = (
    "net_power_w",
    "net_energy_j_per_km",
    "damper_power_w",
    "aw_rms_mps2",
    "tyre_load_rms_rel",
    "travel_rms_m",
    "travel_peak_m",
    "active_fraction",
    "mode_switches",
    "final_soc",
    "energy_balance_error_j",
)
"""A cell's figures (SI units in the names):

* ``net_power_w``: mean power into the battery's open-circuit voltage after every loss of
  the chain (W, > 0 harvested, < 0 drawn by the active mode);
* ``net_energy_j_per_km``: the same per km driven (J/km);
* ``damper_power_w``: mean power absorbed by the mechanical damper and the machine (W);
* ``aw_rms_mps2``: ISO 2631-1 W_k-weighted RMS body acceleration (m/s²);
* ``tyre_load_rms_rel``: RMS dynamic tyre load over the static load;
* ``travel_rms_m``, ``travel_peak_m``: RMS and peak |y1 − y2| (m);
* ``active_fraction``: share of the time in the active mode;
* ``mode_switches``: mode changes;
* ``final_soc``: state of charge at the end;
* ``energy_balance_error_j``: the chain's energy balance error (J).

The ride figures leave out the cell's first ``settle_s``; the energy counts from the start.
"""

STATUS_OK = "ok"
STATUS_FAILED = "failed"
MAX_ERROR_CHARS = 400


@dataclass(frozen=True)
class CellOutcome:
    """What a worker returns for one cell.

    Attributes:
        cell_id: The cell's id.
        status: ``ok`` or ``failed``.
        error: Why it failed ("" when ok).
        metrics: :data:`METRICS` (NaN where a failed cell has none).
        compute_s: Wall time of the cell in the worker (s).
        worker: ``host:pid`` of the worker process.
        cpu_s: CPU time of the thread that ran the cell (s).
    """

    cell_id: str
    status: str
    error: str
    metrics: dict[str, float] = field(default_factory=dict)
    compute_s: float = math.nan
    worker: str = ""
    cpu_s: float = math.nan

    @property
    def ok(self) -> bool:
        """The cell ran and every figure is finite."""
        return self.status == STATUS_OK

    def as_record(self) -> dict[str, Any]:
        """Plain data (the journal's)."""
        return asdict(self)

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> CellOutcome:
        """The outcome of :meth:`as_record`'s data."""
        return cls(**record)


def figures(result: ClosedLoopResult, settle_s: float) -> dict[str, float]:
    """:data:`METRICS` of a closed-loop run, the ride figures after ``settle_s``."""
    return {
        "net_power_w": result.mean_harvested_power_w,
        "net_energy_j_per_km": result.net_energy_j_per_km,
        "damper_power_w": result.mean_damper_power_w,
        "aw_rms_mps2": result.aw_rms_mps2(settle_s),
        "tyre_load_rms_rel": result.tyre_load_rms_rel(settle_s),
        "travel_rms_m": result.travel_rms_m(settle_s),
        "travel_peak_m": result.travel_peak_m(settle_s),
        "active_fraction": result.mode_fractions()["active"],
        "mode_switches": float(result.mode_switches),
        "final_soc": result.final_soc,
        "energy_balance_error_j": result.energy_balance_error_j,
    }


def failed_metrics() -> dict[str, float]:
    """Every figure NaN (a failed cell's)."""
    return dict.fromkeys(METRICS, math.nan)


def error_text(exc: BaseException) -> str:
    """An exception as one short line: its type and the first line of its message."""
    first = (str(exc).strip().splitlines() or [""])[0]
    text = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
    return text[:MAX_ERROR_CHARS]


def worker_name() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def warm() -> None:
    """Run a one-block closed loop and its figures: every kernel and filter loads once."""
    from regen_suspension.closed_loop import ClosedLoopScenario

    block_s = ClosedLoopScenario().timing.block_ns * 1e-9
    figures(run_closed_loop(ClosedLoopScenario(duration_s=block_s)), 0.0)


def evaluate(cell: Cell) -> CellOutcome:
    """Run one cell; a refusal, a divergence or an exception is a failed outcome."""
    start, cpu = time.perf_counter(), time.thread_time()
    status, error = STATUS_OK, ""
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            result = run_closed_loop(scenario_from_params(cell.node_params()))
            metrics = figures(result, cell.settle_s)
        bad = [k for k, v in metrics.items() if not math.isfinite(v)]
        if bad:
            status, error = STATUS_FAILED, f"diverged: non-finite {', '.join(bad)}"
    except Exception as exc:  # a cell's failure is one of the study's results
        status, error = STATUS_FAILED, error_text(exc)
    return CellOutcome(
        cell.cell_id,
        status,
        error,
        metrics if status == STATUS_OK else failed_metrics(),
        time.perf_counter() - start,
        worker_name(),
        time.thread_time() - cpu,
    )
