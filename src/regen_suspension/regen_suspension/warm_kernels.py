"""Compile (or load from numba's cache) every closed-loop kernel once, for the install.

``scripts/env.sh`` runs ``python -m regen_suspension.warm_kernels`` after a colcon build, so
that the first ``simulate``, study or node does not pay the compilation: it prints
``[setup] compiling the numerical kernels (once per install)`` when the cache is cold and
nothing when every kernel loads from it. Each kernel is called the ways the cores call it:
with contiguous arrays and with strided column views (a block's columns, also read-only as
the nodes decode them from a message), for the passive, regenerative and active paths,
with and without the boost converter.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from boost_converter_node.chain import Command, PowerChain
from boost_converter_node.params import PowerChainParams
from harvest_controller.plant import LinearLaw
from harvest_controller.roughness import RoughnessEstimator
from quarter_car_node.integrator import QuarterCar
from quarter_car_node.vehicle import DEFAULT_VEHICLE
from regen_graph.contract import Mode
from regen_graph.kernels import notice_prefix
from regen_graph.wire import ActuatorLaw


def warm() -> None:
    """Call every kernel with each argument layout the cores pass it."""
    rng = np.random.default_rng(0)
    block = rng.normal(0.0, 0.2, (20, 5))
    block[:, 1] *= 0.05  # a road elevation (m)
    block[:, 2] *= 1500.0  # an actuator force (N)
    received = block.copy()  # a block decoded from a message: read-only (numba types it apart)
    received.flags.writeable = False
    layouts = (
        [np.ascontiguousarray(block[:, j]) for j in range(3)],  # contiguous
        [block[:, j] for j in range(3)],  # a block's columns
        [received[:, j] for j in range(3)],  # a received block's columns
    )
    for velocity, road, force in layouts:
        car = QuarterCar(DEFAULT_VEHICLE, 1e-3, 400.0)
        for law in (
            ActuatorLaw(damping_ns_per_m=900.0, dead_band_mps=0.03, force_limit_n=2000.0),
            ActuatorLaw(gains=(100.0, -200.0, -2000.0, 50.0)),
        ):
            car.step_block(road, law)
            car.step_into(road, law, np.empty((road.size, 2)), ("body_acceleration_mps2",))
        estimator = RoughnessEstimator(DEFAULT_VEHICLE, 400.0, 1e-3)
        estimator.update(velocity, road, 16.0, LinearLaw(damping_ns_per_m=900.0))
        estimator.update_speeds(velocity, road, force, LinearLaw(damping_ns_per_m=900.0))
        for converter in (True, False):
            chain = PowerChain(PowerChainParams().replace(converter_enabled=converter))
            for command in (
                Command(Mode.REGENERATIVE, 900.0, force_limit_n=2000.0),
                Command(Mode.ACTIVE, 0.0, 0.0, 0.0, -2000.0, 0.0, force_limit_n=2000.0),
            ):
                chain.law_for(command)
                chain.process_block(velocity, force, 1e-3)


def main(argv: list[str] | None = None) -> int:
    """Warm the kernels; says so on stderr when it compiles."""
    del argv
    notice_prefix("[setup]")
    start = time.perf_counter()
    from regen_graph.kernels import NOTICE

    warm()
    if NOTICE.told:
        print(f"[setup] kernels compiled in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
