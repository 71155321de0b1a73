"""Harvest controller: roughness, state of charge and preference decide the mode."""

import regen_graph  # noqa: F401  (first: one BLAS thread, see regen_graph)
