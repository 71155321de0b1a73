"""The graph layer of the simulator: contract, lockstep, run totals, topics, node support.

Every package of the simulator stands on this one (and on pure cores), never on another
package's node module. Without rclpy: :mod:`.contract` (modes, channel layouts, node
names), :mod:`.wire` (the actuator law and the command as they travel), :mod:`.lockstep`
(which blocks may go out, the join of a node's inputs), :mod:`.totals` (the totals of a
run), :mod:`.kernels` (how the cores' numba kernels are compiled and cached, and the
choice of the pure-Python reference). With rclpy: :mod:`.graph` (topics, types, QoS,
codecs), :mod:`.node_support` (parameters, health, ``main()``) and :mod:`.stop` (SIGINT
and SIGTERM).
"""

import os as _os

# Importing any package of the simulator imports this one first. Every matrix of the
# cores is tiny: BLAS threads only contend for the cores (measured: a 4x4 matrix
# exponential goes from ~12 us to 50 us and worse with two threads).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
