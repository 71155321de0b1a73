"""Two-degree-of-freedom quarter car: dynamics, integrator, transfer functions, oracle."""
