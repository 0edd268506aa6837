"""``cdpr-fcn tune``: the PID tuning procedure of Section 3.4 (sims.experiments.tuning)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .common import emit, robot_fmus, robot_from


def register(sub: Any) -> None:
    """``cdpr-fcn tune``: the PID tuning procedure of Section 3.4 (see sims/experiments/tuning/)."""

    def _cmd_tune(args: argparse.Namespace) -> int:
        emit(cli_run(args, log=lambda m: print(m, file=sys.stderr)), args.json, cli_text)
        return 0

    t = sub.add_parser(
        "tune",
        help="tune the FCN's PID from a P-only step experiment (Section 3.4, Eqs. 15-18)",
        description="Step f_ref with a P-only controller (co-simulation, or a recorded CSV), fit "
        "M (a discrete-time output-error model, or 2nd/3rd order with dead time), G = M / (K_p "
        "(1 - M)) (Eq. 16), and the PID R = K_p + K_i/s + K_d s/(T_f s + 1) with gain crossover "
        "w_gc and phase margin phi_m (Eqs. 17, 18); the free parameter is fixed by K_i (default "
        "14.3), K_d, a gain margin or a phase crossover. Margins with python-control.",
    )
    t.add_argument(
        "--from-csv",
        metavar="FILE",
        help="recorded step: columns time, f_ref, f_mean (or the master's quoted names "
        '"time","Controller.f_ref","Controller.f_mean"); needs --k-p-step',
    )
    t.add_argument(
        "--k-p-step",
        type=float,
        metavar="KP",
        help="K_p of the step experiment (co-simulated default 1.0: several oscillations)",
    )
    t.add_argument(
        "--k-i-step",
        type=float,
        metavar="KI",
        help="identify from a PI loop K_p_step + KI/s instead of P-only (G = M / (R (1 - M)), "
        "Eq. 16 generalized; co-simulated with --k-p-step default 0.01)",
    )
    t.add_argument("--w-gc", type=float, default=17.6, help="gain crossover (rad/s)")
    t.add_argument("--phi-m", type=float, default=80.0, help="phase margin (deg)")
    free = t.add_mutually_exclusive_group()
    free.add_argument("--k-i", type=float, help="integral gain (default 14.3, the paper's)")
    free.add_argument("--k-d", type=float, help="derivative gain instead of K_i")
    free.add_argument("--gain-margin-db", type=float, metavar="X", help="wanted gain margin (dB)")
    free.add_argument("--w-pc", type=float, metavar="X", help="wanted phase crossover (rad/s)")
    t.add_argument(
        "--t-f",
        type=float,
        default=None,
        metavar="S",
        help="derivative filter time constant of the designed PID (s; default FcnController.fmu's "
        "0.0005; 0: Eq. 15 exactly)",
    )
    t.add_argument(
        "--model",
        choices=("discrete", "continuous"),
        default="discrete",
        help="P-only identification: discrete-time output-error model (default) or continuous "
        "2nd/3rd order with dead time",
    )
    t.add_argument(
        "--order",
        choices=("auto", "1", "2", "3"),
        default="auto",
        help="model order (continuous P-only: 2 or 3; PI path: 1 or 2; the discrete model "
        "chooses its orders by BIC)",
    )
    t.add_argument(
        "--robot",
        metavar="FILE",
        help="robot TOML file (default: the IPAnema Mini): the step runs on its plant (FMUs "
        "built into build/fmus-<sha8> unless --fmu-dir is given)",
    )
    t.add_argument(
        "--fmu-dir",
        default=None,
        metavar="DIR",
        help="built FMUs (default build/fmus for the Mini, build/fmus-<sha8> for another robot)",
    )
    t.add_argument(
        "--f-ref0",
        type=float,
        default=None,
        help="f_ref before the step (N; default f_ref - (f_max - f_min)/6: 15 on the Mini)",
    )
    t.add_argument(
        "--f-ref1",
        type=float,
        default=None,
        help="f_ref after the step (N; default f_ref + (f_max - f_min)/6: 20 on the Mini)",
    )
    t.add_argument("--t-step", type=float, default=1.0, help="time of the step (s)")
    t.add_argument("--t-end", type=float, default=3.0, help="end of the experiment (s)")
    t.add_argument(
        "--position",
        type=float,
        nargs=3,
        default=None,
        metavar=("X", "Y", "Z"),
        help="where the platform rests (m; default the robot's home)",
    )
    t.add_argument("--plot", metavar="FILE.png", help="step fit and Bode plot of H = R G")
    t.add_argument(
        "--check",
        action="store_true",
        help="closed-loop step of f_ref with the designed gains in the co-simulation "
        "(overshoot, settling time, steady-state error)",
    )
    t.add_argument("--json", action="store_true", help="print one JSON object")
    t.set_defaults(func=_cmd_tune)


def cli_run(args: Any, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """``cdpr-fcn tune``: the step data (CSV or co-simulation), :func:`tune`, the plot, and with
    ``--check`` the closed-loop step of the designed gains (:func:`closed_loop_step`).

    ``--k-i-step KI`` selects the PI identification path (the experiment's loop is closed by
    ``K_p_step + KI / s``; co-simulated with ``K_p_step`` default :data:`DEFAULT_PI_STEP`)."""
    from sims.experiments.figures import plot_tuning
    from sims.experiments.scenarios import (
        Settings,
        is_mini,
        loop_path,
        robot_home,
        robot_parameters,
    )
    from sims.experiments.study import tuning_step
    from sims.experiments.tuning import (
        DEFAULT_K_P_STEP,
        DEFAULT_PI_STEP,
        DEFAULT_T_F,
        TuningError,
        closed_loop_step,
        public,
        read_step_csv,
        run_step_experiment,
        tune,
    )

    free = {
        "K_i": args.k_i,
        "K_d": getattr(args, "k_d", None),
        "gain_margin_db": args.gain_margin_db,
        "w_pc": args.w_pc,
    }
    if sum(v is not None for v in free.values()) > 1:
        raise TuningError("give only one of --k-i, --k-d, --gain-margin-db, --w-pc")
    k_i_step = getattr(args, "k_i_step", None)
    robot_file = getattr(args, "robot", None)
    robot = robot_from(robot_file)
    step0, step1 = tuning_step(robot)
    f_ref0 = step0 if getattr(args, "f_ref0", None) is None else args.f_ref0
    f_ref1 = step1 if getattr(args, "f_ref1", None) is None else args.f_ref1
    position = tuple(robot_home(robot)[:3]) if args.position is None else tuple(args.position)
    system, extra = None, {}
    fmu_dir = args.fmu_dir
    if not is_mini(robot) and not args.from_csv:  # the robot's loop and FMUs
        robot, fmu_dir = robot_fmus(robot_file, fmu_dir)
        extra = robot_parameters(robot, "fcn", fmu_dir)
        extra.pop("Controller.f_ref", None)  # the step drives it
        extra["Plant.preset"] = "none"
        system = loop_path(Settings(fmu_dir=Path(fmu_dir), robot=robot))
    fmu_dir = fmu_dir or "build/fmus"
    if args.from_csv:
        if args.k_p_step is None:
            raise TuningError(
                "--from-csv needs --k-p-step: the proportional gain the step was recorded with "
                "(Eq. 16)"
            )
        data = read_step_csv(args.from_csv)
    else:
        if log:
            log(f"running the step experiment in the co-simulation (FMUs in {fmu_dir})")
        if k_i_step is not None:
            kp = args.k_p_step if args.k_p_step is not None else DEFAULT_PI_STEP["K_p"]
        else:
            kp = args.k_p_step if args.k_p_step is not None else DEFAULT_K_P_STEP
        data = run_step_experiment(
            kp,
            f_ref0,
            f_ref1,
            args.t_step,
            args.t_end,
            position,
            fmu_dir,
            system=system,
            parameters={**extra, **({"Controller.K_i": k_i_step} if k_i_step is not None else {})},
        )
    order = args.order if args.order == "auto" else int(args.order)
    result = tune(
        data,
        K_p_step=args.k_p_step if args.from_csv else data.K_p,
        K_i_step=k_i_step,
        w_gc=args.w_gc,
        phi_m=args.phi_m,
        order=order,
        model_class=getattr(args, "model", "discrete"),
        T_f=DEFAULT_T_F if getattr(args, "t_f", None) is None else args.t_f,
        **free,
    )
    if args.plot:
        plot_tuning(result, data, args.plot)
        result["plot"] = str(args.plot)
    if getattr(args, "check", False):
        if log:
            log("closed-loop step of f_ref with the designed gains (co-simulation)")
        chk = closed_loop_step(
            {k: result[k] for k in ("K_p", "K_i", "K_d", "T_f")},
            f_ref0,
            f_ref1,
            position=position,
            fmu_dir=fmu_dir,
            system=system,
            parameters=extra,
        )
        result["check"] = {k: v for k, v in chk.items() if k != "data"}
    out = public(result)
    out["robot"] = robot.name
    if not is_mini(robot):  # the paper's values are the Mini's: not shown beside another robot
        out.pop("paper", None)
    return out


def cli_text(res: Mapping[str, Any]) -> str:
    """Human-readable report, with the paper's values beside (the Mini only)."""
    p = res.get("paper")

    def f(v: Any, fmt: str) -> str:
        return "inf" if v is None else format(v, fmt)

    def ref(key: str, fmt: str) -> str:  # the paper's value, beside the Mini's only
        return "" if p is None else format(p[key], fmt)

    mdl = res["model"]
    if mdl.get("model_class") == "discrete":
        ident = (
            f"identified M(q): output-error model n_a = {mdl['na']}, n_b = {mdl['nb']}, "
            f"n_k = {mdl['nk']}, static gain {mdl['K']:.4g}; fit R^2 = {res['fit_r2']:.6f}"
        )
    elif mdl.get("identification") == "PI":
        core = (
            f"tau = {mdl['tau']:.4g} s"
            if mdl["order"] == 1
            else f"w = {mdl['w']:.4g} rad/s, zeta = {mdl['zeta']:.4g}"
        )
        ident = (
            f"identified M(s) of the PI loop (K_p = {mdl['K_p_step']:g}, K_i = "
            f"{mdl['K_i_step']:g}): order {mdl['order']}, {core}, z = {mdl['z'] * 1e3:.3g} ms, "
            f"T = {mdl['T'] * 1e3:.3g} ms, static gain {mdl['K_static']:.4g}; "
            f"fit R^2 = {res['fit_r2']:.5f}"
        )
    else:
        ident = (
            f"identified M(s): order {mdl['order']}, K = {mdl['K']:.4g}, w = {mdl['w']:.4g} "
            f"rad/s, zeta = {mdl['zeta']:.4g}, T = {mdl['T'] * 1e3:.3g} ms"
            + (f", p = {mdl['p']:.4g} rad/s" if mdl["p"] else "")
            + f"; fit R^2 = {res['fit_r2']:.5f}"
        )
    lines = [
        f"step data: {res['source']}  (oscillations: {res['oscillations']})",
        ident,
        "identified G: "
        + ", ".join(
            f"G(j{g['w']:.4g}) = {g['abs']:.4g} at {g['phase_deg']:.1f} deg"
            for g in res["G"].values()
        ),
        f"design: w_gc = {res['w_gc_design']:g} rad/s, phi_m = {res['phi_m_design']:g} deg, "
        f"T_f = {res['T_f'] * 1e3:g} ms, free parameter fixed by {res['mode']}",
        f"{'':>18} {'tool':>10} {'paper' if p is not None else '':>10}",
        f"{'K_p':>18} {res['K_p']:>10.4g} {ref('K_p', '>10.4g')}",
        f"{'K_i (1/s)':>18} {res['K_i']:>10.4g} {ref('K_i', '>10.4g')}",
        f"{'K_d (s)':>18} {res['K_d']:>10.4g} {ref('K_d', '>10.4g')}",
        f"{'gain margin (dB)':>18} {f(res['gain_margin_db'], '>10.3g')} "
        f"{ref('gain_margin_db', '>10.3g')}",
        f"{'w_pc (rad/s)':>18} {f(res['w_pc'], '>10.4g')} {ref('w_pc', '>10.4g')}",
        f"{'phase margin (deg)':>18} {f(res['phase_margin_deg'], '>10.4g')} "
        f"{ref('phi_m', '>10.4g')}",
        f"{'w_gc (rad/s)':>18} {f(res['w_gc'], '>10.4g')} {ref('w_gc', '>10.4g')}",
        f"{'GM, FMU PID (dB)':>18} {f(res['margins_discrete']['gain_margin_db'], '>10.3g')} "
        f"{'':>10} (the discrete PID FcnController.fmu runs, at "
        f"{f(res['margins_discrete']['w_pc'], '.4g')} rad/s)",
        f"closed loop stable: {res['closed_loop_stable']}",
    ]
    if "check" in res:
        c = res["check"]
        lines.append(
            f"closed-loop step check: {c['status']}; overshoot {f(c['overshoot_pct'], '.3g')} %, "
            f"settling (2 %) {f(c['settling_time_s'], '.3g')} s, rise {f(c['rise_time_s'], '.3g')} "
            f"s, steady-state error of the mean force {f(c['steady_state_error_n'], '.3g')} N"
            + (f" ({c['error']})" if c.get("error") else "")
        )
    lines += [f"warning: {w}" for w in res["warnings"]]
    if "plot" in res:
        lines.append(f"plot written to {res['plot']}")
    return "\n".join(lines)
