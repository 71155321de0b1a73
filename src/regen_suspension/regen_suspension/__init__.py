"""System package: launch files, runner, MCAP recording and replay, Rerun bridge, studies."""

import regen_graph  # noqa: F401  (first: one BLAS thread, see regen_graph)
