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

from quarter_car_node.compiled import kernel

FloatArray = npt.NDArray[np.float64]

HEAD, COUNT, TOTAL, SEEN, PHI0, WINDOW, CHANGED, IO = range(8)
"""Entries of ``io``: the oldest block in the ring, the blocks in it, their samples, the
samples seen since the reset (the state, whole numbers as floats), then the outputs: Φ0,
the samples in the window, and 1.0 if the block changed the estimate (else 0.0); its size."""
SAMPLES, SUMSQ, EXPECTED = range(3)
"""Rows of the ring of blocks: samples kept, their sum of squares (N²), their number times
σ²₁."""

OK, NON_FINITE = 0, 1
"""Return codes of :func:`update`."""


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
    _PRELOADED = True
