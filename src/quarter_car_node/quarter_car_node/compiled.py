"""How the numerical kernels are compiled, cached and switched to the Python reference.

One owner for the compile options, the cache, the choice between the kernels and the
pure-Python reference, and numpy's semantics of the scalar helpers every kernel uses.

The per-sample loops of the closed loop (the car's block step, the roughness estimator's
filter and window, the power chain's averaged model) are compiled by numba, ahead of their
first call and cached on disk, so that a user pays the compilation once per install:

* ``cache=True``: numba keeps the machine code next to the module, in the install space's
  ``__pycache__`` (one cache per colcon install); where that is not writable (an install
  owned by another user, a read-only image), in the user's ``~/.cache/numba``; and wherever
  ``NUMBA_CACHE_DIR`` points, if it is set. An entry is reused while the source file, numba
  and the CPU are the same; anything else recompiles it (a rebuilt workspace does).
* ``fastmath=False``: IEEE arithmetic in the order written. LLVM may neither reassociate
  sums nor contract ``a*b + c`` into a fused multiply-add (checked in the tests on the
  kernels' machine code), so a kernel that writes an expression as the numpy code did gets
  its bits: the car's states, the band-pass filter and the sums are bit for bit those of
  the reference. Where the reference leaves the order to a library (a BLAS dot product, a
  SIMD ``expm1``), the kernel's result differs in the last bits (see each kernel).
* ``error_model="numpy"``: a division by zero gives inf or NaN, as in numpy, instead of
  raising; the kernels rely on it exactly where the numpy code did.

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


def kernel(function: _F) -> _F:
    """Compile ``function`` with :data:`KERNEL_OPTIONS` (lazily, at its first call)."""
    return numba.njit(**KERNEL_OPTIONS)(function)


def flat64(values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``np.asarray(values, dtype=np.float64).reshape(-1)``, without the view when 1-D."""
    a = np.asarray(values, dtype=np.float64)
    return a if a.ndim == 1 else a.reshape(-1)


@kernel
def maximum(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.maximum`` of two floats: a unless b is larger; a NaN propagates."""
    return a if (a >= b or np.isnan(a)) else b


@kernel
def minimum(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.minimum`` of two floats: a unless b is smaller; a NaN propagates."""
    return a if (a <= b or np.isnan(a)) else b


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
