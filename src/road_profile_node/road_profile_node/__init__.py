"""Road profiles (ISO 8608) and the road under a moving wheel, block by block."""

import regen_graph  # noqa: F401  (first: one BLAS thread, see regen_graph)
