"""The roughness estimator's block update, compiled.

This is :meth:`harvest_controller.roughness.RoughnessEstimator.update`'s kernel.

Per block: the tyre-load signal m1·ÿ1 + m2·ÿ2, the band-pass filter (second-order sections
in direct form II transposed, as ``scipy.signal.sosfilt`` runs them: the same products and
sums in the same order, so the filtered samples and the filter state are scipy's to the
bit), the sum of squares of the samples kept, and the sliding window of blocks. The window
is a ring of (samples, sum of squares, expected) per block, summed oldest first as the
reference's ``sum()`` over its deque does.

The one sum whose order the reference leaves to a library is the block's sum of squares
(``np.dot``: OpenBLAS, with its own blocking and fused multiply-adds); here it is summed
from the first sample on. Both are within n·ε of the exact sum of the (positive) squares,
n the samples kept in the block (50 at the default rates: ≤ 5.6e-15 relative, and
typically a few 1e-16), and so is the estimate Φ0 = Σ F² / Σ σ²₁ made of them.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from regen_graph.kernels import kernel, pairwise_leaf
from road_profile_node.iso8608 import class_index

FloatArray = npt.NDArray[np.float64]

HEAD, COUNT, TOTAL, SEEN, PHI0, WINDOW, CHANGED, CLASS, SPEED, UNIT, COUNTED, UNIT_SPEED, IO = (
    range(13)
)
"""Entries of ``io``: the oldest block in the ring, the blocks in it, their samples, the
samples seen since the reset (the state, whole numbers as floats), then the outputs: Φ0,
the samples in the window, 1.0 if the block changed the estimate (else 0.0), the ISO 8608
class index of Φ0 (:func:`update_speeds`), the block's mean speed (m/s, its too); then
:func:`update_speeds`' inputs: σ²₁, whether the block is counted (1.0 or 0.0) and the
speed σ²₁ is for (NaN: none yet); its size."""
SAMPLES, SUMSQ, EXPECTED = range(3)
"""Rows of the ring of blocks: samples kept, their sum of squares (N²), their number times
σ²₁."""

OK, NON_FINITE, BAD_SPEED, NEW_SPEED, LONG_BLOCK = 0, 1, 2, 3, 4
"""Return codes of :func:`update` (``OK``, ``NON_FINITE``) and :func:`update_speeds`."""

_class_index = kernel(class_index)
"""``iso8608.class_index`` compiled (the same function: the same numbers)."""


@kernel
def update(
    sos: FloatArray,
    zi: FloatArray,
    body: FloatArray,
    wheel: FloatArray,
    m1: float,
    m2: float,
    settle_n: int,
    unit: float,
    counted: bool,
    window_n: int,
    io: FloatArray,
    ring: FloatArray,
) -> int:  # pragma: no cover - compiled
    """One block: filter (``zi`` in place), count it into the window, estimate.

    Args:
        sos: The filter's second-order sections (sections × 6).
        zi: The filter state (sections × 2), advanced in place.
        body: Body accelerations (m/s²).
        wheel: Wheel accelerations (m/s²), as many.
        m1: Sprung mass (kg).
        m2: Unsprung mass (kg).
        settle_n: Samples left out at the start.
        unit: σ²₁ of the block's speed and law (N² per m³/rad).
        counted: False when the block cannot be weighed (no stationary model).
        window_n: Samples of a full window.
        io: ``IO`` entries (the state in place, the outputs on return).
        ring: The window's blocks, 3 × (window_n + 2), a ring (rows ``SAMPLES``, ``SUMSQ``,
            ``EXPECTED``).

    Returns:
        ``OK`` or ``NON_FINITE`` (a non-finite sample: nothing done).
    """
    n = body.size
    for i in range(n):
        if not (np.isfinite(body[i]) and np.isfinite(wheel[i])):
            return NON_FINITE
    io[CHANGED] = 0.0
    if n == 0:
        return OK
    sections = sos.shape[0]
    seen = int(io[SEEN])
    start = max(settle_n - seen, 0)
    io[SEEN] = seen + n
    sumsq = 0.0
    for i in range(n):
        x = m1 * body[i] + m2 * wheel[i]
        for s in range(sections):
            y = sos[s, 0] * x + zi[s, 0]
            zi[s, 0] = sos[s, 1] * x - sos[s, 4] * y + zi[s, 1]
            zi[s, 1] = sos[s, 2] * x - sos[s, 5] * y
            x = y
        if i >= start:
            sumsq += x * x
    kept = n - start if start < n else 0
    if not counted or kept == 0:
        return OK
    size = ring.shape[1]
    head, count = int(io[HEAD]), int(io[COUNT])
    slot = (head + count) % size
    ring[SAMPLES, slot] = kept
    ring[SUMSQ, slot] = sumsq
    ring[EXPECTED, slot] = unit * kept
    count += 1
    total = int(io[TOTAL]) + kept
    while total - int(ring[SAMPLES, head]) >= window_n:
        total -= int(ring[SAMPLES, head])
        head = (head + 1) % size
        count -= 1
    io[HEAD], io[COUNT], io[TOTAL] = head, count, total
    window_sumsq = 0.0
    expected = 0.0
    for j in range(count):
        k = (head + j) % size
        window_sumsq += ring[SUMSQ, k]
        expected += ring[EXPECTED, k]
    io[PHI0] = window_sumsq / expected if expected > 0.0 else 0.0
    io[WINDOW] = total
    io[CHANGED] = 1.0
    return OK


@kernel
def update_speeds(
    sos: FloatArray,
    zi: FloatArray,
    body: FloatArray,
    wheel: FloatArray,
    speeds: FloatArray,
    m1: float,
    m2: float,
    settle_n: int,
    window_n: int,
    io: FloatArray,
    ring: FloatArray,
) -> int:  # pragma: no cover - compiled
    """:func:`update` of a block with the vehicle's speed per sample, and the class of Φ0.

    The block's speed is the mean of ``speeds`` as ``np.mean`` takes it (numpy's pairwise
    sum over the count), into ``io[SPEED]``; the block is weighed with ``io[UNIT]`` and
    ``io[COUNTED]``, the caller's σ²₁ for the speed ``io[UNIT_SPEED]``. Nothing else is done
    (``io`` but its ``SPEED`` as it was, the filter and the window too) when the speed is not
    a number > 0 (``BAD_SPEED``), when it is not the one σ²₁ is for (``NEW_SPEED``: the
    caller sets σ²₁ for it and calls again), when a sample is not finite (``NON_FINITE``),
    or when the block has more than 128 samples (``LONG_BLOCK``: numpy sums those in a tree
    of halves, which would need room here; the caller takes the mean). After a block that
    changed the estimate, ``io[CLASS]`` is the class index of Φ0 as
    ``roughness.class_index_of`` takes it.
    """
    n = speeds.size
    if n > 128:
        return LONG_BLOCK  # (the caller takes the mean: numpy's tree of halves)
    speed = pairwise_leaf(speeds, 0, n) / n if n else np.nan
    io[SPEED] = speed
    if not (np.isfinite(speed) and speed > 0.0):
        return BAD_SPEED
    if speed != io[UNIT_SPEED]:
        return NEW_SPEED
    status = update(
        sos, zi, body, wheel, m1, m2, settle_n, io[UNIT], io[COUNTED] != 0.0, window_n, io,
        ring,
    )  # fmt: skip
    if status == OK and io[CHANGED] != 0.0:
        phi0 = io[PHI0]
        # (roughness.class_index_of: 0 for a Φ0 that is not a positive number)
        io[CLASS] = _class_index(phi0) if (np.isfinite(phi0) and phi0 > 0.0) else 0
    return status


_PRELOADED = False


def preload() -> None:
    """Compile or load :func:`update` for contiguous and strided blocks, once a process.

    (See ``quarter_car_node.car_kernel.preload``: before the loop, not in its first block.)
    """
    global _PRELOADED
    if _PRELOADED:
        return
    for samples in (np.zeros(2), np.zeros((2, 2))[:, 0]):  # contiguous, strided
        update(
            np.zeros((1, 6)), np.zeros((1, 2)), samples, samples, 1.0, 1.0, 0, 1.0, True, 1,
            np.zeros(IO), np.zeros((3, 3)),
        )  # fmt: skip
        update_speeds(
            np.zeros((1, 6)), np.zeros((1, 2)), samples, samples, samples, 1.0, 1.0, 0, 1,
            np.zeros(IO), np.zeros((3, 3)),
        )  # fmt: skip
    _PRELOADED = True
