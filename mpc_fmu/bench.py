"""Per-cycle compute time of the MPC, with the harness of ``sims/bench.py`` (``_timed``).

:func:`bench_mpc_step` times full :meth:`MpcController.step` cycles (IK at the measured pose,
linearization, discretization, condensing, QP) in closed loop along trajectory 3 at 1 m/s on the
rigid platform of :mod:`mpc_fmu.rigid_sim` (the platform integration is done outside the timed
call, from precomputed states). :func:`compare_solvers` runs the same closed-loop cycles with
several QP back ends on identical QPs and reports time, iterations, status and agreement; it is
what docs/mpc.md quotes (``python -m mpc_fmu.bench``).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from .algorithm import DEFAULTS, MpcController, ReferenceEstimator

__all__ = ["bench_mpc_step", "compare_solvers", "record_run", "BENCH_HORIZONS"]

# horizons (steps of 1 ms) of the cost study; the blocks grow with the horizon (5 steps each)
BENCH_HORIZONS = (10, 20, 40, 80)


def _blocks_for(horizon: int) -> int:
    """Move blocks of 5 steps each (the default's 20/4), at least 1."""
    return max(1, horizon // 5)


def record_run(duration: float = 0.45, horizon: int = DEFAULTS["horizon"]) -> list[tuple]:
    """Closed-loop inputs of each cycle of trajectory 3 (r0 -> r3, 1 m/s) with the default MPC:
    [(x_des, x, xd, f, xd_des, xdd_des), ...], replayable into any controller."""
    from cdpr import POSITIONS, ipanema_mini
    from trajectory_fmu.profile import PointToPoint

    from .platform import rk4_step

    robot = ipanema_mini()
    ctrl = MpcController(robot, horizon=horizon, blocks=_blocks_for(horizon))
    traj = PointToPoint(np.zeros(6), np.array([*POSITIONS["r3"], 0, 0, 0]), 1.0, t_start=0.01)
    est = ReferenceEstimator()
    z = np.zeros(12)
    f = np.full(robot.m, robot.f_ref)
    out = []
    for i in range(int(round(duration / ctrl.T))):
        x_des = traj.pose(i * ctrl.T)
        xd_des, xdd_des = est.update(x_des, ctrl.T)
        inputs = (x_des, z[:6].copy(), z[6:].copy(), f.copy(), xd_des, xdd_des)
        out.append(inputs)
        f = ctrl.step(*inputs).f_cmd
        z = rk4_step(robot, z, f, ctrl.T)
    return out


def bench_mpc_step(cycles: int) -> dict[str, float]:
    """Median and 99th percentile (us) of one full MPC cycle at the default horizon, and the
    medians for :data:`BENCH_HORIZONS` (keys ``mpc_step_us_h<N>``).

    The recorded closed-loop inputs (trajectory 3 at 1 m/s, through the end of the motion and
    beyond, where the force limits are active) are replayed cyclically into a fresh controller
    per horizon, so every timed cycle is a real one with a warm-started QP.
    """
    from cdpr import ipanema_mini
    from sims.bench import _timed

    robot = ipanema_mini()
    run = record_run()
    out: dict[str, float] = {}
    for horizon in sorted({DEFAULTS["horizon"], *BENCH_HORIZONS}):
        ctrl = MpcController(robot, horizon=horizon, blocks=_blocks_for(horizon))
        n_h = cycles if horizon == DEFAULTS["horizon"] else max(200, cycles // 4)

        def cycle(k: int, ctrl: MpcController = ctrl) -> None:
            ctrl.step(*run[k % len(run)])

        t = _timed(cycle, n_h)
        out[f"mpc_step_us_h{horizon}"] = round(float(np.median(t)), 2)
        if horizon == DEFAULTS["horizon"]:
            out["mpc_step_us"] = round(float(np.median(t)), 2)
            out["mpc_step_p99_us"] = round(float(np.percentile(t, 99)), 2)
    return out


def compare_solvers(
    solvers: tuple[str, ...] = ("daqp", "osqp"),
    horizon: int = DEFAULTS["horizon"],
    reference: str = "scipy",
) -> dict[str, dict[str, float]]:
    """Solve the QPs of a recorded closed-loop run (trajectory 3, 1 m/s) with each solver.

    Each solver gets its own controller fed the same recorded inputs, so every cycle's QP is the
    same for all of them; per solver: median and p99 solve time of the QP alone (us), median and
    max iterations, the number of cycles not solved, and the largest deviation of the first
    force command from the ``reference`` solver's (N). The reference is solved on the same QPs.
    """
    from cdpr import ipanema_mini

    robot = ipanema_mini()
    run = record_run(horizon=horizon)
    ctrls = {
        s: MpcController(robot, horizon=horizon, blocks=_blocks_for(horizon), solver=s)
        for s in (*solvers, reference)
    }
    times: dict[str, list[float]] = {s: [] for s in ctrls}
    iters: dict[str, list[int]] = {s: [] for s in ctrls}
    fails = dict.fromkeys(ctrls, 0)
    cmds: dict[str, list[np.ndarray]] = {s: [] for s in ctrls}
    for inputs in run:
        for s, c in ctrls.items():
            solver = c.solver
            raw_solve = solver.solve

            def timed_solve(H, g, lb, ub, raw_solve=raw_solve, s=s):  # noqa: ANN001, ANN202
                t0 = time.perf_counter_ns()
                res = raw_solve(H, g, lb, ub)
                times[s].append((time.perf_counter_ns() - t0) / 1e3)
                return res

            solver.solve = timed_solve
            res = c.step(*inputs)
            solver.solve = raw_solve
            iters[s].append(res.iterations)
            fails[s] += res.status != 0
            cmds[s].append(res.f_cmd)
            # all controllers continue from the reference's command: identical QPs next cycle
        ref_cmd = ctrls[reference].f_prev.copy()
        for c in ctrls.values():
            c.f_prev = ref_cmd.copy()
    ref = np.array(cmds[reference])
    table = {}
    for s in ctrls:
        t = np.array(times[s][50:])  # after the first cycles' setup
        table[s] = {
            "median_us": round(float(np.median(t)), 1),
            "p99_us": round(float(np.percentile(t, 99)), 1),
            "iter_median": float(np.median(iters[s])),
            "iter_max": int(max(iters[s])),
            "not_solved": int(fails[s]),
            "max_dev_N": float(np.abs(np.array(cmds[s]) - ref).max()),
        }
    return table


def main() -> None:
    """``python -m mpc_fmu.bench [cycles]``: the step bench and the solver comparison as JSON."""
    cycles = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    print(json.dumps({"bench": bench_mpc_step(cycles), "solvers": compare_solvers()}, indent=1))


if __name__ == "__main__":
    main()
