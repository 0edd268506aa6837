"""``cdpr-fcn bench``: per-cycle compute times, as medians over many repetitions.

Benchmarks, not tests: the machine is shared and noisy, so each figure is a median (with the
99th percentile where it matters) and the machine is reported; compare ratios within one run.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable

import numpy as np

__all__ = ["run_bench", "machine_info", "BENCHMARKS"]


def machine_info() -> str:
    """CPU model, core count, Python and numpy versions of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.system()} {platform.release()}"
    )


def _timed(fn: Callable[[int], object], cycles: int, warmup: int = 200) -> np.ndarray:
    """Wall time of each call fn(k), k = 0..cycles-1, in microseconds (after a warm-up)."""
    for k in range(warmup):
        fn(k)
    out = np.empty(cycles)
    clock = time.perf_counter_ns
    for k in range(cycles):
        t0 = clock()
        fn(k)
        out[k] = clock() - t0
    return out / 1e3


def bench_fcn_step(cycles: int) -> dict[str, float]:
    """One full FcnController cycle (IK + Algorithm 1 + Algorithm 2 + PID + offsets), pulley model.

    The pose moves along the line from r0 to r2 and back and the forces vary, so that no cycle
    repeats the previous one's numbers.
    """
    from cdpr import ipanema_mini
    from fcn_fmu.algorithm import FcnController

    robot = ipanema_mini()
    ctrl = FcnController(robot, kinematics="pulley")
    period = 2000
    s = 0.18 * np.abs(np.sin(np.pi * np.arange(period) / period))
    poses = np.zeros((period, 6))
    poses[:, 0] = s
    rng = np.random.default_rng(0)
    forces = robot.f_ref + 3.0 * rng.standard_normal((period, robot.m))

    def cycle(k: int) -> None:
        j = k % period
        ctrl.step(poses[j], forces[j])

    t = _timed(cycle, cycles)
    return {
        "fcn_step_us": round(float(np.median(t)), 2),
        "fcn_step_p99_us": round(float(np.percentile(t, 99)), 2),
    }


# name -> function(cycles) returning a dict of results; later issues add the plant, the MPC and
# the co-simulation here
BENCHMARKS: dict[str, Callable[[int], dict[str, float]]] = {
    "fcn": bench_fcn_step,
}


def run_bench(cycles: int = 10_000, only: list[str] | None = None) -> dict[str, object]:
    """Run the benchmarks (all, or those named in ``only``); result keys as in the README."""
    names = only or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise ValueError(f"unknown benchmark(s) {unknown}; known: {sorted(BENCHMARKS)}")
    if cycles < 1:
        raise ValueError(f"--cycles must be >= 1, got {cycles}")
    result: dict[str, object] = {"cycles": cycles}
    for name in names:
        result.update(BENCHMARKS[name](cycles))
    result["machine"] = machine_info()
    return result
