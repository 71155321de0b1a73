"""Electric damper, rectifier, PWM boost converter and battery: what is really harvested."""

import regen_graph  # noqa: F401  (first: one BLAS thread, see regen_graph)
