"""Two-degree-of-freedom quarter car: dynamics, integrator, transfer functions, oracle."""

import os as _os

# Every matrix here is tiny: BLAS threads only contend for the two cores (measured: a
# 4x4 matrix exponential goes from ~12 us to 50 us and worse with two threads).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
