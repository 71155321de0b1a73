"""The compiled kernels against the pure-Python reference, on one machine, in one process.

What must agree to the bit: whatever the kernel computes with the reference's operations in
the reference's order (the car's states, the band-pass filter, numpy's pairwise sums, and,
with numpy's own SIMD transcendentals off, every number of the power chain). What may
differ, and by how much: where the reference leaves the order to a library (BLAS dot
products, numpy's AVX-512 expm1/log1p/log/power), each tolerance is derived beside its
assertion.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from boost_converter_node import chain_kernel
from boost_converter_node.chain import PowerChain
from harvest_controller.plant import LinearLaw
from harvest_controller.roughness import RoughnessEstimator, RoughnessParams
from quarter_car_node.integrator import QuarterCar
from quarter_car_node.model import state_space
from quarter_car_node.vehicle import DEFAULT_VEHICLE
from regen_graph.kernels import (
    COMPILING_MESSAGE,
    KernelError,
    check_kernel,
    pairwise_stack_size,
)
from regen_graph.wire import ActuatorLaw
from regen_suspension.bench_core import default_scenario, summary_figures, switching_scenario
from regen_suspension.closed_loop import run_closed_loop

EPS = float(np.finfo(np.float64).eps)
LAWS = (
    ActuatorLaw(),
    ActuatorLaw.ideal_damper(1000.0),
    ActuatorLaw(damping_ns_per_m=988.0, dead_band_mps=0.035, force_limit_n=2000.0),
    ActuatorLaw(gains=(2000.0, -5000.0, -3000.0, 400.0), force_limit_n=300.0),
    ActuatorLaw(gains=(0.0, 0.0, -2500.0, 0.0), damping_ns_per_m=300.0, dead_band_mps=0.01,
                force_limit_n=250.0),
)  # fmt: skip


def test_unknown_kernel_is_refused() -> None:
    assert check_kernel("reference") == "reference"
    with pytest.raises(KernelError, match="allowed are compiled, reference"):
        QuarterCar(kernel="fast")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- the car


def test_car_states_are_the_reference_loops_to_the_bit() -> None:
    rng = np.random.default_rng(1)
    compiled = QuarterCar(DEFAULT_VEHICLE, 1e-3, 400.0)
    reference = QuarterCar(DEFAULT_VEHICLE, 1e-3, 400.0, kernel="reference")
    road_start = 0.0
    for k in range(300):
        n = int(rng.choice([0, 1, 7, 50]))
        road = road_start + np.cumsum(rng.normal(0.0, 3e-3, n))
        road_start = float(road[-1]) if n else road_start
        law = LAWS[k % len(LAWS)]
        a, b = compiled.step_block(road, law), reference.step_block(road, law)
        assert np.array_equal(a.states, b.states), k
        assert np.array_equal(a.time_s, b.time_s) and np.array_equal(
            a.road_rate_mps, b.road_rate_mps
        )
        for name in (
            "suspension_travel_m",
            "tyre_deflection_m",
            "damper_velocity_mps",
            "mechanical_damper_force_n",
            "dynamic_tyre_load_n",
            "road_elevation_m",
        ):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name  # fmt: skip
        if not n:
            continue
        # The force's g·x is OpenBLAS's dot product in the reference (fused multiply-adds,
        # its own order), a sum from the left here: each within 4·ε·Σ|terms| of the exact
        # one, so within 8·ε·Σ|terms| of each other (c_e·dz and the clip are exact).
        x = b.states
        v = x[:, 3] - x[:, 2]
        dz = np.sign(v) * np.maximum(np.abs(v) - law.dead_band_mps, 0.0)
        terms = np.abs(x) @ np.abs(np.asarray(law.gains)) + law.damping_ns_per_m * np.abs(dz)
        assert np.all(np.abs(a.actuator_force_n - b.actuator_force_n) <= 8 * EPS * terms)
        # The accelerations: A[2:]·x + B[2:]·[y0, ẏ0, F], seven products, the same bound, plus
        # the force's own difference times its coefficient.
        ss = state_space(DEFAULT_VEHICLE, 400.0)
        u = np.column_stack((b.road_y0, b.road_rate_mps, b.actuator_force_n))
        for row, name in ((2, "body_acceleration_mps2"), (3, "wheel_acceleration_mps2")):
            scale = np.abs(x) @ np.abs(ss.A[row]) + np.abs(u) @ np.abs(ss.B[row])
            df = np.abs(a.actuator_force_n - b.actuator_force_n) * abs(ss.B[row, 2])
            assert np.all(np.abs(getattr(a, name) - getattr(b, name)) <= 16 * EPS * scale + df)
    assert np.array_equal(compiled.state, reference.state)


def test_car_refuses_a_non_finite_road_and_keeps_its_state() -> None:
    car = QuarterCar()
    car.step_block(np.full(5, 0.01), ActuatorLaw())
    before = car.state
    with pytest.raises(ValueError, match="finite elevations"):
        car.step_block(np.array([0.0, np.nan]), ActuatorLaw())
    assert np.array_equal(car.state, before) and car.steps == 5


# ----------------------------------------------------------------------------- roughness


@pytest.mark.parametrize(
    "params", [RoughnessParams(), RoughnessParams(window_s=0.3, settle_s=0.07)]
)
def test_roughness_filter_and_window_agree(params: RoughnessParams) -> None:
    rng = np.random.default_rng(2)
    compiled = RoughnessEstimator(DEFAULT_VEHICLE, 400.0, 1e-3, params)
    reference = RoughnessEstimator(DEFAULT_VEHICLE, 400.0, 1e-3, params, kernel="reference")
    for k in range(500):
        n = int(rng.choice([0, 1, 7, 20, 50]))
        body, wheel = rng.normal(0.0, 1.0, n), rng.normal(0.0, 8.0, n)
        law = LinearLaw(damping_ns_per_m=float(rng.choice([0.0, 988.0])))
        a = compiled.update(body, wheel, 16.0 + k % 3, law)
        b = reference.update(body, wheel, 16.0 + k % 3, law)
        assert np.array_equal(compiled._zi, reference._zi)  # scipy's sections, bit for bit
        assert (a.class_index, a.valid, a.window_s) == (b.class_index, b.valid, b.window_s)
        # Σ F_bp² per block: np.dot (OpenBLAS) against a sum from the first sample; both
        # within n·ε relative of the exact sum of n positive squares (n ≤ 50).
        assert a.phi0_m3_per_rad == pytest.approx(b.phi0_m3_per_rad, rel=2 * 50 * EPS, abs=0)


def test_roughness_leaves_unweighable_blocks_out_as_the_reference() -> None:
    # An undamped car (no mechanical damper, the machine open) has no stationary model.
    rng = np.random.default_rng(3)
    ests = [
        RoughnessEstimator(DEFAULT_VEHICLE, 0.0, 1e-3, kernel=k) for k in ("compiled", "reference")
    ]
    for _ in range(20):
        body, wheel = rng.normal(size=50), rng.normal(size=50)
        a, b = (e.update(body, wheel, 16.0, LinearLaw()) for e in ests)
        assert a == b and a.window_s == 0.0
    with pytest.raises(ValueError, match="must be finite"):
        ests[0].update(np.array([np.inf]), np.array([0.0]), 16.0, LinearLaw())


# ----------------------------------------------------------------------------- the chain


def test_pairwise_sum_is_numpys() -> None:
    rng = np.random.default_rng(4)
    for n in [*range(1, 300), 1000, 1023, 4097, 33333, 10**6 + 3]:
        x = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, n)
        size = pairwise_stack_size(n)
        assert size <= n  # (a spare row of a work table holds it)
        stack = np.full(size, np.nan)
        assert chain_kernel._pairwise(x, 0, n, stack) == np.add.reduce(x), n
        # a stretch of a longer array, as the kernels sum the rows of their work tables
        padded = np.concatenate((rng.normal(size=7), x, rng.normal(size=3)))
        assert chain_kernel._pairwise(padded, 7, n, stack) == np.add.reduce(x), n
        if size:  # a stack too short gives NaN, not a write past its end
            assert math.isnan(chain_kernel._pairwise(x, 0, n, np.zeros(4))), n


def _golden_module():  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(Path(__file__).parent))
    try:
        import test_power_chain_speed_equivalence as golden
    finally:
        sys.path.pop(0)
    return golden


def _golden_series(kernel: str) -> np.ndarray:
    golden = _golden_module()
    inputs, _, _ = golden._load()
    original = golden.PowerChain
    golden.PowerChain = lambda params=None: PowerChain(params, kernel=kernel)  # type: ignore[assignment,misc]
    try:
        return golden.run(inputs)
    finally:
        golden.PowerChain = original


def test_chain_agrees_with_the_reference_on_the_golden_series() -> None:
    compiled, reference = _golden_series("compiled"), _golden_series("reference")
    # Modes and the sample counts are decided identically.
    columns = _golden_module().COLUMNS
    counts = ("samples", "synchronous_samples", "infeasible_samples", "battery_limit_samples")
    exact = [columns.index(c) for c in ("mode", *counts)]
    assert np.array_equal(compiled[:, exact], reference[:, exact])
    # numpy's AVX-512 expm1/log1p/log/power (SVML) against libm's: a few ulp per call; the
    # converter loss is the small difference of the energy identity's terms, which turns
    # them into up to 3.3e-12 relative on this series (1e-11 leaves a factor 3).
    np.testing.assert_allclose(compiled, reference, rtol=1e-11, atol=1e-15)


def test_chain_is_the_reference_to_the_bit_with_libm_transcendentals() -> None:
    """With numpy's SIMD transcendentals off, both call libm: every value is the same."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    env = dict(os.environ)
    if features.get("AVX512F"):
        env["NPY_DISABLE_CPU_FEATURES"] = "X86_V4"
    script = textwrap.dedent(
        f"""
        import sys
        import numpy as np
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import test_compiled_kernels as t
        a, b = t._golden_series("compiled"), t._golden_series("reference")
        print("differing", int(np.sum(a != b)), "of", a.size)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert re.search(r"differing 0 of \d+", out.stdout), out.stdout


def test_chain_kernel_refuses_non_finite_samples() -> None:
    chain = PowerChain()
    with pytest.raises(ValueError, match="must be finite"):
        chain.process_block(np.array([0.1, np.nan]), np.array([1.0, 2.0]), 1e-3)
    assert chain.battery_percentage == chain.params.battery.initial_soc


# ----------------------------------------------------------------------------- compiled code


def test_kernels_are_compiled_without_fused_multiply_adds_or_reference_counts(
    tmp_path: Path,
) -> None:
    """fastmath off: LLVM contracts no a·b + c into an FMA (it would round once, not twice);
    and no kernel calls numba's reference counting (``_nrt=False``, numba's private flag:
    a numba that dropped it would bring the atomic counts back).

    numba shows no machine code of a kernel it loaded from its cache, so this compiles them
    afresh in a process of its own (an empty NUMBA_CACHE_DIR).
    """
    script = textwrap.dedent(
        """
        import re
        from boost_converter_node import chain_kernel
        from harvest_controller import roughness_kernel
        from quarter_car_node import car_kernel
        from regen_graph import kernels
        from regen_suspension.closed_loop import ClosedLoopScenario, run_closed_loop

        run_closed_loop(ClosedLoopScenario(duration_s=1.0))  # compiles every kernel
        fma = re.compile(r"\\bv?f(n)?m(add|sub)\\d{3}[sp]d\\b")
        modules = (kernels, car_kernel, roughness_kernel, chain_kernel)
        checked = 0
        for m in modules:
            for name in dir(m):
                kernel = getattr(m, name)
                if getattr(kernel, "signatures", None):
                    for asm in kernel.inspect_asm().values():
                        assert not fma.search(asm), name
                        assert "NRT_incref" not in asm and "NRT_decref" not in asm, name
                        checked += 1
        print("checked", checked)
        """
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=900,
        check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert int(re.search(r"checked (\d+)", out.stdout).group(1)) >= 15  # type: ignore[union-attr]


# ----------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize(
    "scenario", [default_scenario(), switching_scenario()], ids=["default", "b_d_b"]
)
def test_closed_loop_summary_figures_agree_to_1e_12(scenario: object) -> None:
    compiled = run_closed_loop(scenario, "compiled")  # type: ignore[arg-type]
    reference = run_closed_loop(scenario, "reference")  # type: ignore[arg-type]
    assert np.array_equal(compiled.mode, reference.mode)
    assert compiled.mode_switches == reference.mode_switches
    a, b = summary_figures(compiled), summary_figures(reference)
    for key, value in b.items():
        assert a[key] == pytest.approx(value, rel=1e-12, abs=1e-300), key
    # The per-sample signals. Under the default scenario's regenerative law the car's states
    # are the reference's to the bit; an active law's force limit follows the roughness
    # estimate (rounding-close, see above), so there the states are within rounding.
    travel, ref_travel = compiled.suspension_travel_m, reference.suspension_travel_m
    if set(reference.mode.tolist()) == {1}:
        np.testing.assert_array_equal(travel, ref_travel)
    rms = float(np.sqrt(np.mean(ref_travel**2)))
    assert float(np.max(np.abs(travel - ref_travel))) <= 1e-12 * rms
    np.testing.assert_allclose(compiled.soc, reference.soc, rtol=1e-13)


# ----------------------------------------------------------------------------- the cache


def _run_car_kernel(env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    code = (
        "import numpy as np\n"
        "from quarter_car_node.integrator import QuarterCar\n"
        "from regen_graph.wire import ActuatorLaw\n"
        "QuarterCar().step_block(np.zeros(3), ActuatorLaw())\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True,
        timeout=300, check=False,
    )  # fmt: skip


def test_a_cold_cache_says_it_compiles_once_and_honours_numba_cache_dir(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    first = _run_car_kernel(env, tmp_path)
    assert first.returncode == 0, first.stderr
    assert COMPILING_MESSAGE in first.stderr
    assert list((tmp_path / "cache").rglob("car_kernel.step_block*.nbi"))
    second = _run_car_kernel(env, tmp_path)
    assert second.returncode == 0 and COMPILING_MESSAGE not in second.stderr


def test_where_the_install_space_is_not_writable_the_users_cache_is_used(tmp_path: Path) -> None:
    """numba's fallback for a read-only install (e.g. one owned by root), as documented.

    Simulated by refusing the in-tree cache location (root may write to read-only
    directories, so permissions cannot show it here).
    """
    home = tmp_path / "home"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))
    code = (
        "from numba.core import caching\n"
        "caching.InTreeCacheLocator.from_function = classmethod(lambda cls, f, s: None)\n"
        "import numpy as np\n"
        "from quarter_car_node.integrator import QuarterCar\n"
        "from regen_graph.wire import ActuatorLaw\n"
        "QuarterCar().step_block(np.zeros(3), ActuatorLaw())\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
        timeout=300, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert COMPILING_MESSAGE in result.stderr
    assert list((home / ".cache" / "numba").rglob("car_kernel.step_block*.nbi"))


def test_the_compile_options_are_in_the_cache_key(tmp_path: Path) -> None:
    """numba's own key leaves the options out: a kernel whose file did not change would load
    the code of other options. Here a kernel cached with one set of options is compiled
    again with another (then each is loaded from the cache)."""
    module = tmp_path / "optkernel.py"
    module.write_text(
        textwrap.dedent(
            """
            import sys
            import numpy as np
            from regen_graph import kernels
            if sys.argv[1] == "other":
                kernels.KERNEL_OPTIONS["boundscheck"] = True

            @kernels.kernel
            def total(a):
                s = 0.0
                for i in range(a.size):
                    s += a[i]
                return s

            total(np.ones(3))
            print("loaded", sum(total.stats.cache_hits.values()))
            """
        )
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def loaded(options: str) -> bool:
        out = subprocess.run(
            [sys.executable, str(module), options], env=env, cwd=tmp_path,
            capture_output=True, text=True, timeout=300, check=False,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr[-2000:]
        return "loaded 1" in out.stdout

    assert not loaded("same")  # a cold cache: compiled
    assert loaded("same")
    assert not loaded("other")  # other options: compiled again, not the first's code
    assert loaded("other") and loaded("same")  # each kept beside the other
