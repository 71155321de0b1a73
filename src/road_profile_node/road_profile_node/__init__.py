"""Road profiles (ISO 8608) and the graph contract shared by every package.

The road core generates profiles and publishes the elevation under the wheel; graph.py
defines topic names, message types, channel layouts and QoS for the whole simulator.
"""

import os as _os

# Every matrix here is tiny: BLAS threads only contend for the two cores (measured: a
# 4x4 matrix exponential goes from ~12 us to 50 us and worse with two threads).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
