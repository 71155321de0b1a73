"""How the numerical kernels are compiled, cached and switched to the Python reference.

One owner for the compile options, the cache, the choice between the kernels and the
pure-Python reference, and numpy's semantics of the scalar helpers every kernel uses. It
lives in the graph layer, which every package stands on, so that the car, the controller
and the converter share it without depending on one another.

The per-sample loops of the closed loop (the car's block step, the roughness estimator's
filter and window, the power chain's averaged model) are compiled by numba, ahead of their
first call and cached on disk, so that a user pays the compilation once per install:

* ``cache=True``: numba keeps the machine code next to the module, in the install space's
  ``__pycache__`` (one cache per colcon install); where that is not writable (an install
  owned by another user, a read-only image), in the user's ``~/.cache/numba``; and wherever
  ``NUMBA_CACHE_DIR`` points, if it is set. An entry is reused while the source file, numba,
  the CPU and the options below are the same; anything else recompiles it (a rebuilt
  workspace does).
* ``fastmath=False``: IEEE arithmetic in the order written. LLVM may neither reassociate
  sums nor contract ``a*b + c`` into a fused multiply-add (checked in the tests on the
  kernels' machine code), so a kernel that writes an expression as the numpy code did gets
  its bits: the car's states, the band-pass filter and the sums are bit for bit those of
  the reference. Where the reference leaves the order to a library (a BLAS dot product, a
  SIMD ``expm1``), the kernel's result differs in the last bits (see each kernel).
* ``error_model="numpy"``: a division by zero gives inf or NaN, as in numpy, instead of
  raising; the kernels rely on it exactly where the numpy code did.
* No reference counting (numba's ``_nrt=False``): the kernels allocate nothing (their
  callers own every array) and so need none of numba's runtime. With it, every array a
  kernel hands to a helper or slices costs two atomic reference counts, which numba's
  pruning pass leaves wherever they straddle a branch (numba issue 2350): measured on the
  power chain's block step, 5.1 µs of its 9.6 µs in active mode went on them. ``_nrt``
  is numba's private flag (numba is pinned; a test checks the kernels' machine code holds
  no reference count). Without the runtime a kernel cannot allocate: where one needs
  room (:func:`pairwise_sum`'s stack) its caller hands it over.

``REFERENCE`` selects the pure-Python implementations the kernels were checked against
(the oracle of the tests, and the baseline of ``benchmark core``).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any, Final, Literal, TypeVar

import numba
import numpy as np
import numpy.typing as npt
from numba.core import event
from numba.core.caching import FunctionCache

Kernel = Literal["compiled", "reference"]
COMPILED: Final = "compiled"
"""The numba kernels (the default)."""
REFERENCE: Final = "reference"
"""The pure-Python and numpy implementations the kernels were checked against."""
KERNELS: Final = (COMPILED, REFERENCE)

KERNEL_OPTIONS: Final[dict[str, Any]] = {
    "cache": True,
    "fastmath": False,
    "error_model": "numpy",
    "nogil": True,
    "boundscheck": False,
    "_nrt": False,
}
"""Options of every kernel (see the module docstring)."""

COMPILING_MESSAGE: Final = "compiling the numerical kernels (once per install)"

_F = TypeVar("_F", bound=Callable[..., Any])


class KernelError(ValueError):
    """An unknown kernel name."""


def check_kernel(kernel: str) -> Kernel:
    """The kernel name, checked.

    Raises:
        KernelError: if it is neither ``compiled`` nor ``reference``.
    """
    if kernel == COMPILED:
        return COMPILED
    if kernel == REFERENCE:
        return REFERENCE
    raise KernelError(f"unknown kernel {kernel!r}: allowed are {', '.join(KERNELS)}")


class _OptionsCache(FunctionCache):
    """numba's on-disk cache of a kernel, with the kernel's compile options in its key.

    numba keys an entry by the signature, the CPU and the function's bytecode, and drops
    its entries when the function's source file changes; options set here, in another
    file, are in neither, so a kernel whose own file did not change would load its code
    compiled with the old options. Here they are in the key: other options, another entry.
    """

    def __init__(self, py_func: Callable[..., Any], options: dict[str, Any]) -> None:
        super().__init__(py_func)
        self._options_key = repr(sorted(options.items()))

    def _index_key(self, sig: Any, codegen: Any) -> tuple[Any, ...]:
        key: tuple[Any, ...] = super()._index_key(sig, codegen)
        return (*key, self._options_key)


def _compile(function: _F, options: dict[str, Any]) -> _F:
    dispatcher = numba.njit(**{**options, "cache": False})(function)
    if options["cache"]:
        # (what njit's cache=True does, with the options in the key: Dispatcher._cache)
        dispatcher._cache = _OptionsCache(function, options)
    return dispatcher


def kernel(function: _F) -> _F:
    """Compile ``function`` with :data:`KERNEL_OPTIONS` (lazily, at its first call).

    It must not allocate (no ``np.empty``, no array returned): without numba's runtime
    that does not compile.
    """
    return _compile(function, KERNEL_OPTIONS)


def is_flat64(values: object) -> bool:
    """A 1-D float64 ndarray: what :func:`flat64` passes through as it is."""
    return type(values) is np.ndarray and values.dtype is _FLOAT64 and values.ndim == 1


def flat64(values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``np.asarray(values, dtype=np.float64).reshape(-1)``, without the view when 1-D."""
    if is_flat64(values):
        return values  # type: ignore[return-value]  # (the cores' blocks, several a block)
    a = np.asarray(values, dtype=np.float64)
    return a if a.ndim == 1 else a.reshape(-1)


_FLOAT64 = np.dtype(np.float64)


@kernel
def maximum(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.maximum`` of two floats: a unless b is larger; a NaN propagates."""
    return a if (a >= b or np.isnan(a)) else b


@kernel
def minimum(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.minimum`` of two floats: a unless b is smaller; a NaN propagates."""
    return a if (a <= b or np.isnan(a)) else b


@kernel
def pairwise_leaf(
    a: npt.NDArray[np.float64], lo: int, n: int
) -> float:  # pragma: no cover - compiled
    """Sum of a[lo:lo + n], n ≤ 128, as numpy adds it: eight accumulators, then the rest.

    (numpy's pairwise sum of at most 128 elements, any stride: :func:`pairwise_sum`'s leaf.)
    """
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    m = n - n % 8
    while i < m:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


def pairwise_stack_size(n: int) -> int:
    """Entries of the stack :func:`pairwise_sum` needs for n elements.

    None up to 128, and never more than n (4 a level of halving, and a level for the leaves).
    """
    if n <= 128:
        return 0
    levels = 1
    m = n
    while m > 128:
        m = m // 2 + 8  # (the larger half is at most n/2 + 8)
        levels += 1
    return 4 * (levels + 1)


@kernel
def pairwise_sum(
    a: npt.NDArray[np.float64], start: int, n: int, stack: npt.NDArray[np.float64]
) -> float:  # pragma: no cover - compiled
    """Sum of a[start:start + n] as ``np.add.reduce`` adds it (``pairwise_sum_DOUBLE``).

    Above 128 elements numpy adds the sums of two halves (the first a multiple of 8
    long), recursively; here the same tree is walked with a stack (a recursive kernel
    crashes when numba loads it from its cache: numba issue 6061), in ``stack``, the
    caller's (a kernel allocates nothing): :func:`pairwise_stack_size` entries, at most n
    (a spare row of a work table); NaN if it is shorter. The start lets a kernel sum a row
    of its work table through one flat view of it.
    """
    if n <= 128:
        return pairwise_leaf(a, start, n)
    # Entry 4k + 0, 1, 2: the k-th pending stretch (start, length, stage); 4k + 3: the
    # k-th partial sum. The depth is at most a quarter of the stack.
    depth = stack.size // 4
    top = 0
    stack[0], stack[1], stack[2] = start, n, 0.0
    count = 0  # partial sums on the stack
    while top >= 0:
        lo, m = int(stack[4 * top]), int(stack[4 * top + 1])
        if m <= 128:
            stack[4 * count + 3] = pairwise_leaf(a, lo, m)
            count += 1
            top -= 1
            continue
        if top + 1 >= depth:
            return np.nan  # (a stack too short for n: see pairwise_stack_size)
        half = m // 2
        half -= half % 8
        stage = stack[4 * top + 2]
        if stage == 0.0:
            stack[4 * top + 2] = 1.0
            top += 1
            stack[4 * top], stack[4 * top + 1], stack[4 * top + 2] = lo, half, 0.0
        elif stage == 1.0:
            stack[4 * top + 2] = 2.0
            top += 1
            stack[4 * top], stack[4 * top + 1], stack[4 * top + 2] = lo + half, m - half, 0.0
        else:
            count -= 1
            stack[4 * count - 1] = stack[4 * count - 1] + stack[4 * count + 3]
            top -= 1
    return stack[3]


class _CompileNotice(event.Listener):
    """Says once per process, on stderr, that a kernel is being compiled (a cold cache).

    numba raises its ``numba:compile`` event only when it compiles, never when it loads a
    kernel from the cache, so a warm install stays silent.
    """

    def __init__(self) -> None:
        super().__init__()
        self.prefix = "[regen_suspension]"
        self.told = False
        self._lock = threading.Lock()

    def on_start(self, event: event.Event) -> None:
        with self._lock:
            if not self.told:
                self.told = True
                print(f"{self.prefix} {COMPILING_MESSAGE}", file=sys.stderr, flush=True)

    def on_end(self, event: event.Event) -> None:
        pass


NOTICE: Final = _CompileNotice()
"""The listener; :func:`notice_prefix` sets what it prints before the message."""
event.register("numba:compile", NOTICE)


def notice_prefix(prefix: str) -> None:
    """Set the prefix of the compile notice (``[setup]`` in the install's warm-up)."""
    NOTICE.prefix = prefix
