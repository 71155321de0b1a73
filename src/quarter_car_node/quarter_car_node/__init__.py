"""Two-degree-of-freedom quarter car: dynamics, integrator, transfer functions, oracle."""

import regen_graph  # noqa: F401  (first: one BLAS thread, see regen_graph)
