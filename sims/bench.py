"""``cdpr-fcn bench``: per-cycle compute times, as medians over many repetitions.

Benchmarks, not tests: the machine is shared and noisy, so each figure is a median (with the
99th percentile where it matters) and the machine is reported; compare ratios within one run.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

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
    try:
        load = f", load average {os.getloadavg()[0]:.2f}"
    except OSError:
        load = ""
    threads = os.environ.get("OPENBLAS_NUM_THREADS")
    blas = f", BLAS threads {threads}" if threads else ""
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.system()} {platform.release()}{load}{blas}"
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


def _fmus() -> Path:
    """The project's FMUs, built once per process into a temp dir (benchmarks time the code of
    this checkout, not whatever an earlier build left in build/fmus)."""
    if not _BUILT:
        from sims.build import build_all

        out = Path(tempfile.mkdtemp(prefix="cdpr-fcn-bench-"))
        build_all(out)
        _BUILT.append(out)
    return _BUILT[0]


_BUILT: list[Path] = []


def bench_plant_step(cycles: int) -> dict[str, float]:
    """One 1 ms doStep of CdprPlant.fmu through fmpy (inputs set, outputs read), while moving.

    The command is the nominal IK of r(t) = 0.09 (1 - cos(2 pi t / T)) x, T = 0.565 s: back and
    forth between r0 and r2 with 1 m/s peak speed.
    """
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cdpr import inverse_kinematics, ipanema_mini
    from sims.master import _extracted

    robot = ipanema_mini()
    fmu = _fmus() / "CdprPlant.fmu"
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=_extracted(fmu),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="bench",
    )
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    T, h = 0.565, 1e-3
    period = int(round(T / h))
    l_cmd = np.empty((period, robot.m))
    for k in range(period):
        x = np.zeros(6)
        x[0] = 0.09 * (1.0 - np.cos(2.0 * np.pi * k * h / T))
        l_cmd[k] = inverse_kinematics(robot, x, "pulley").l
    l_vr = [vr[f"l_cmd[{i}]"] for i in range(1, robot.m + 1)]
    out_vr = [v.valueReference for v in md.modelVariables if v.causality == "output"]

    def step(k: int) -> None:
        slave.setReal(l_vr, l_cmd[k % period].tolist())
        slave.doStep(k * h, h)
        slave.getReal(out_vr)

    try:
        t = _timed(step, cycles, warmup=period)
    finally:
        slave.terminate()
        slave.freeInstance()
    return {
        "plant_step_us": round(float(np.median(t)), 2),
        "plant_step_p99_us": round(float(np.percentile(t, 99)), 2),
    }


def bench_cosim(cycles: int) -> dict[str, float]:
    """Real-time factor of the closed loop Trajectory + FcnController + CdprPlant in the master.

    Simulated seconds per wall second for r0 -> r3 at 1 m/s, then rest (at least 2 s).
    """
    from sims.master import simulate
    from sims.systems import FCN_LOOP_SSD

    stop = max(2.0, round(cycles * 1e-3 / 5, 3))
    params = {"Trajectory.t_start": 0.2, "Trajectory.v_max": 1.0}
    simulate(FCN_LOOP_SSD, _fmus(), 0.05, 1e-3, parameters=params, progress=False)  # warm-up
    t0 = time.perf_counter()
    simulate(FCN_LOOP_SSD, _fmus(), stop, 1e-3, parameters=params, progress=False)
    wall = time.perf_counter() - t0
    return {"cosim_rtf": round(stop / wall, 3), "cosim_sim_s": stop}


def bench_setup(cycles: int) -> dict[str, float]:
    """Set-up and tear-down of one run of the FCN loop: fresh instances against a reused pool.

    ``simulate`` of a single 1 ms step, median over ``max(20, cycles // 250)`` runs: with fresh
    instances (model descriptions read, 3 FMUs instantiated, parameters set, initialized,
    terminated, freed) and with :class:`sims.master.InstancePool` (reset instead of freed and
    instantiated; what a sweep worker does between points).
    """
    from sims.master import InstancePool, read_ssd, simulate
    from sims.systems import FCN_LOOP_SSD

    spec = read_ssd(FCN_LOOP_SSD)
    runs = max(20, cycles // 250)
    fmus = _fmus()

    def run(pool: InstancePool | None) -> Callable[[int], object]:
        return lambda k: simulate(spec, fmus, 1e-3, 1e-3, progress=False, pool=pool)

    with InstancePool() as pool:
        fresh, pooled = _timed(run(None), runs, 2), _timed(run(pool), runs, 2)
    return {
        "run_setup_ms": round(float(np.median(fresh)) / 1e3, 2),
        "run_setup_pooled_ms": round(float(np.median(pooled)) / 1e3, 2),
    }


def bench_mpc(cycles: int) -> dict[str, float]:
    """One full MpcController cycle at the default and other horizons (mpc_fmu.bench)."""
    from mpc_fmu.bench import bench_mpc_step

    return bench_mpc_step(cycles)


# name -> function(cycles) returning a dict of results
BENCHMARKS: dict[str, Callable[[int], dict[str, float]]] = {
    "fcn": bench_fcn_step,
    "mpc": bench_mpc,
    "plant": bench_plant_step,
    "cosim": bench_cosim,
    "setup": bench_setup,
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
    if "fcn_step_us" in result and "mpc_step_us" in result:
        # FCN and MPC timed by the same harness in this one process
        result["fcn_mpc_cost_ratio"] = round(result["fcn_step_us"] / result["mpc_step_us"], 4)
    result["machine"] = machine_info()
    return result
