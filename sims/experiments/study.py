"""``cdpr-fcn study``: the paper's Section 4 method applied to the user's robot.

For a robot file (any redundantly-constrained CDPR the FMUs are built for) :func:`run_study`

1. finds the wrench-feasible border (Eqs. 3, 4, the platform's weight) along the line from the
   robot's home pose through each of its named points (:attr:`cdpr.Robot.points`), as Figure 5
   does for the Mini's r1..r3 (:func:`cdpr.workspace.line_search`, R = I);
2. tunes the FCN's PID on that robot's plant with Section 3.4's procedure (a P-only step of
   f_ref at home, the identified loop, Eqs. 17/18; :mod:`sims.experiments.tuning`), and checks
   the design by a closed-loop step: the FCN runs below use these gains when the check settles,
   else the paper's (the report says which);
3. runs the disturbance test of Section 4.3 at each named point for IK and FCN: a payload
   placed on the platform and removed (:func:`payload_mass`: the robot file's
   ``[study] payload_mass``, the paper's 2.916 kg on the Mini, else half the largest payload
   for which home stays wrench-feasible, :func:`max_home_payload`);
4. runs the line experiments of Section 4.4 (static, and dynamic at three speeds: the Figure 8
   analogue) from home to each named point for IK and FCN;
5. states, computed from those runs (:func:`verdict`), whether FCN keeps p (Eq. 12) and the
   force level (|f_bar - f_ref|, Eq. 20) better than IK on that robot.

:func:`write_study_report` writes ``report.md`` with its figures. ``quick=True`` runs fewer
points and shorter holds (:data:`QUICK`) so that one study costs well under a minute of wall
time on the Mini.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cdpr import Robot
from sims.cosim.master import InstancePool, MasterError
from sims.experiments.scenarios import (
    P_SCALE,
    PAYLOAD_MASS,
    Settings,
    disturbance,
    is_mini,
    robot_home,
    robot_parameters,
    robot_points,
    static_line,
    trajectory,
)

__all__ = [
    "StudyPlan",
    "FULL",
    "QUICK",
    "STUDY_SPEEDS",
    "EQUAL_FORCE_FRACTION",
    "max_home_payload",
    "payload_weight_per_kg",
    "payload_skip_reason",
    "payload_mass",
    "default_payload",
    "border_lines",
    "tuning_step",
    "verdict",
    "run_study",
    "write_study_report",
    "headline",
]

#: the dynamic line experiments' peak speeds (m/s): the paper's three (Section 4.4)
STUDY_SPEEDS = (1 / 3, 2 / 3, 1.0)

# ASSUMPTION: two runs keep the forces "equally well" when their figures differ by less than
# 0.5 % of the robot's force range f_max - f_min (for p: p_scale times that, Eq. 12). The
# stationary windows average 0.5 s at 1 ms of a noise-free plant, so the simulation resolves far
# less (mN); the threshold is what a force sensor of such a robot resolves (load cells:
# 0.1-1 % of their range), below which a difference does not count as better or worse.
EQUAL_FORCE_FRACTION = 0.005


@dataclass(frozen=True)
class StudyPlan:
    """How long and how much a study runs.

    ``points``: how many named points get the disturbance test (None: all); ``lines``: how many
    lines (home -> named point, shortest first) get the line experiments (None: all);
    ``t_place``, ``t_hold``, ``t_after``: the disturbance's times (s); ``n_poses``, ``hold``:
    the static line's poses and their hold (s); ``t_after_line``: rest after a dynamic line (s);
    ``t_step``, ``t_end``: the tuning step's times (s)."""

    points: int | None
    lines: int | None
    t_place: float
    t_hold: float
    t_after: float
    n_poses: int
    hold: float
    t_after_line: float
    t_step: float
    t_end: float


#: the study as the paper's evaluation runs it (``cdpr-fcn reproduce``'s settling times)
FULL = StudyPlan(None, None, 3.0, 4.0, 2.0, 25, 0.35, 1.0, 1.0, 3.0)
#: ``--quick``: two disturbance points, the shortest line, short holds
QUICK = StudyPlan(2, 1, 1.0, 1.5, 0.5, 6, 0.25, 0.3, 0.6, 1.8)


# --- statics: the payload and the border ---------------------------------------------------------


def max_home_payload(
    robot: Robot,
    *,
    method: str = "lp",
    kinematics: str = "pulley",
    rel_tol: float = 1e-3,
    m_cap: float = 1e6,
) -> float:
    """The largest payload (kg, a point mass at the platform origin) for which the robot's home
    pose stays wrench-feasible (Eqs. 3, 4), by bisection on the platform mass.

    The bracket grows from the platform mass by doubling until home is infeasible (RuntimeError
    past ``m_cap`` kg: the home pose would hold any load), then is halved until it is at most
    ``rel_tol`` of the result wide; the lower end (a feasible mass) is returned. Raises
    ValueError if home is infeasible with no payload.
    """
    from cdpr.workspace import feasible

    home = robot_home(robot)

    def ok(extra: float) -> bool:
        return feasible(robot, home, method, kinematics, mass=robot.mass + extra)

    if not ok(0.0):
        raise ValueError(f"robot {robot.name!r}: the home pose is not wrench-feasible")
    lo, hi = 0.0, max(robot.mass, 1e-3)
    while ok(hi):
        lo, hi = hi, 2.0 * hi
        if hi > m_cap:
            raise RuntimeError(
                f"robot {robot.name!r}: home stays wrench-feasible with {m_cap:g} kg: no payload "
                "limit (give [study] payload_mass in the robot file)"
            )
    while hi - lo > rel_tol * max(lo, 1e-6):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


# ASSUMPTION-free threshold: a payload's weight in the robot's degrees of freedom counts as none
# when it is below 1e-12 of |g| per kg. A gravity vector written normal to the plane gives exact
# zeros; one rotated by a frame transform carries round-off of about 1e-16 |g|, far below this,
# while any physical tilt of the plane (1e-6 rad is already below what a level resolves) is
# far above it.
NO_WEIGHT_FRACTION = 1e-12


def payload_weight_per_kg(robot: Robot) -> np.ndarray:
    """The wrench (N, N m per kg) a point mass at the platform origin adds in the robot's
    degrees of freedom at its home orientation: the DoF rows (:meth:`cdpr.Robot.dof_rows`) of
    Eq. 3's g with one extra kg minus g without it. Shape (n,)."""
    from cdpr.pose import split_pose

    _, R = split_pose(robot_home(robot))
    g1 = robot.gravity_wrench(R, extra_mass=1.0)
    g0 = robot.gravity_wrench(R)
    return np.asarray(robot.dof_rows(g1 - g0), dtype=float)


def payload_skip_reason(robot: Robot) -> str | None:
    """Why a payload cannot disturb the robot's cables (None: it can): gravity has no component
    in its degrees of freedom (a planar robot whose plane is horizontal), so the plane carries
    any weight placed on the platform (:func:`payload_weight_per_kg` below
    :data:`NO_WEIGHT_FRACTION` of |g|)."""
    w = payload_weight_per_kg(robot)
    g = float(np.linalg.norm(robot.gravity))
    if g > 0.0 and float(np.linalg.norm(w)) > NO_WEIGHT_FRACTION * g:
        return None
    dof = ", ".join(_DOF_NAMES[i] for i in robot.dof_index)
    return (
        f"gravity {_fmt_pose(list(robot.gravity))} m/s^2 has no component in the degrees of "
        f"freedom {dof} of {robot.name}: a payload adds {float(np.linalg.norm(w)):.3g} N per "
        "kg there, its weight is carried by the plane and not by the cables, so placing one "
        "does not disturb the cable forces"
    )


_DOF_NAMES = ("x", "y", "z", "a", "b", "theta")


def payload_mass(robot: Robot) -> tuple[float | None, str]:
    """The disturbance test's payload (kg) and where it comes from: the robot file's
    ``[study] payload_mass``; on the IPAnema Mini the paper's 2.916 kg (Section 4.3); else half
    of :func:`max_home_payload`. None and the reason when there is no default payload: the
    robot's cables carry none of a payload's weight (:func:`payload_skip_reason`) or its home
    holds any payload (:func:`max_home_payload`'s ``m_cap``)."""
    table = robot.extras.get("study", {}) if isinstance(robot.extras, Mapping) else {}
    if isinstance(table, Mapping) and "payload_mass" in table:
        value = table["payload_mass"]
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise ValueError(
                f"{robot.source}: field 'study.payload_mass' must be a number > 0 kg, got {value!r}"
            )
        return float(value), "the robot file's [study] payload_mass"
    if is_mini(robot):
        return PAYLOAD_MASS, "the paper's weight (Section 4.3)"
    reason = payload_skip_reason(robot)
    if reason is not None:
        return None, reason
    try:
        m_max = max_home_payload(robot)
    except RuntimeError as exc:
        return None, str(exc)
    return 0.5 * m_max, (
        f"half the largest payload for which home stays wrench-feasible ({m_max:.4g} kg, bisection)"
    )


def default_payload(robot: Robot) -> float:
    """The payload (kg) of :func:`payload_mass` alone; ValueError with the reason (a sentence
    naming the robot) when it has none: the caller has to be given a mass."""
    mass, source = payload_mass(robot)
    if mass is None:
        raise ValueError(source)
    return mass


def border_lines(
    robot: Robot, kinematics: str = "pulley", method: str = "lp", mass: float | None = None
) -> list[dict[str, Any]]:
    """For each named point other than home: the line home -> point, its length and the
    distance from home to the wrench-feasible border along it (mm; None: the line stays
    feasible up to the frame), with the platform's weight (``mass``: another platform mass,
    kg), at R = I (:func:`cdpr.workspace.line_search`; ``method``: its feasibility test)."""
    from cdpr.workspace import line_search

    home = robot_home(robot)
    out = []
    for name, pose in robot_points(robot).items():
        length = float(np.linalg.norm(pose[:3] - home[:3]))
        if length == 0.0:
            continue
        d = line_search(robot, pose[:3], method, kinematics, mass, origin=home[:3])
        out.append(
            {
                "point": name,
                "line_mm": length * 1e3,
                "border_mm": None if d is None else d * 1e3,
                "inside": d is None or d > length,
            }
        )
    return out


#: the static line's ramp between two poses (s) where the step is short: scenarios.static_line's
STATIC_RAMP_S = 0.1


def static_ramp(robot: Robot, borders: list[dict[str, Any]], point: str, n_poses: int) -> float:
    """The ramp (s) between two poses of the static line home -> ``point``: 0.1 s
    (:data:`STATIC_RAMP_S`), or, where a step (the line over n_poses - 1) is longer, the time
    of the fastest move over it that the robot's acceleration limit allows (its
    ``[trajectory] a_max``, bang-bang: 2 sqrt(step / a_max)), whichever is longer.

    The ramp is linear, a velocity jump: one that no a_max-limited move could make shocks the
    platform. Measured on the KNTU planar robot (a_max 7 m/s^2), 76 mm steps in 0.1 s drove
    the cable forces from 32.5 N to -4 .. 121 N and the FCN into a limit cycle that the 0.25 s
    holds never left (f_dev_mean 23 N), while the same steps in 0.21-0.23 s settle (0.8-0.9 N).
    The static case measures the poses, not that shock. The Mini's (a_max 27 m/s^2) steps,
    36 mm in --quick and 7.5 mm in the full study, keep the 0.1 s."""
    length = next(b["line_mm"] for b in borders if b["point"] == point) * 1e-3
    step = length / max(n_poses - 1, 1)
    return max(STATIC_RAMP_S, 2.0 * math.sqrt(step / robot.trajectory_a_max))


# --- tuning ---------------------------------------------------------------------------------


def tuning_step(robot: Robot) -> tuple[float, float]:
    """The f_ref step of the tuning experiment (N): f_ref -+ (f_max - f_min) / 6, i.e. the
    paper's 15 -> 20 N on the Mini (f_ref 17.5 N, range 10-25 N)."""
    half = (robot.f_max - robot.f_min) / 6.0
    return robot.f_ref - half, robot.f_ref + half


def _tune(settings: Settings, plan: StudyPlan, log: Callable[[str], None]) -> dict[str, Any]:
    from sims.experiments.scenarios import loop_path
    from sims.experiments.tuning import (
        DEFAULT_K_P_STEP,
        TuningError,
        closed_loop_step,
        public,
        run_step_experiment,
        tune,
    )

    robot = settings.nominal
    f0, f1 = tuning_step(robot)
    home = robot_home(robot)
    params = {
        "Plant.preset": settings.preset,
        **robot_parameters(settings.robot, "fcn", settings.fmu_dir),
    }
    params.pop("Controller.f_ref", None)  # the step drives it
    system = loop_path(settings)
    t0 = time.perf_counter()
    try:
        data = run_step_experiment(
            DEFAULT_K_P_STEP,
            f0,
            f1,
            plan.t_step,
            plan.t_end,
            tuple(home[:3]),
            settings.fmu_dir,
            system=system,
            parameters=params,
            progress=False,
        )
        result = tune(data, K_p_step=data.K_p)
    except TuningError as exc:
        log(f"study: tuning failed: {exc}")
        return {"ok": False, "error": str(exc), "wall_s": time.perf_counter() - t0}
    gains = {k: result[k] for k in ("K_p", "K_i", "K_d", "T_f")}
    check = closed_loop_step(
        gains,
        f0,
        f1,
        t_step=plan.t_step,
        t_end=plan.t_step + 1.0,
        position=tuple(home[:3]),
        fmu_dir=settings.fmu_dir,
        system=system,
        parameters=params,
    )
    out = public(result)
    out.update(
        {
            "ok": True,
            "f_ref_step": [f0, f1],
            "K_p_step": float(data.K_p),
            "gains": gains,
            "check": {k: v for k, v in check.items() if k != "data"},
            "wall_s": time.perf_counter() - t0,
        }
    )
    return out


# --- the verdict ------------------------------------------------------------------------------


def _compare(fcn: float, ik: float, tol: float) -> int:
    """+1 FCN better (smaller), -1 worse, 0 within ``tol``."""
    if fcn < ik - tol:
        return 1
    if fcn > ik + tol:
        return -1
    return 0


def verdict(
    robot: Robot, disturbances: list[dict[str, Any]], lines: list[dict[str, Any]]
) -> dict[str, Any]:
    """Whether FCN keeps p and the force level better than IK, from the runs.

    Each pair of runs (same point or line and speed, IK and FCN) gives comparisons: the
    disturbance test p and |f_bar - f_ref| before and with the payload, the line experiments
    p_mean and f_dev_mean. A comparison counts as better / worse when FCN's figure is smaller /
    larger than IK's by more than :data:`EQUAL_FORCE_FRACTION` of the force range (times
    p_scale for p), else as equal. FCN keeps a quantity better when it is better in more
    comparisons than worse, and in none by more than the force range (p: p_scale times it).

    Returns ``{"p": {...}, "force_level": {...}, "statement"}``, each with ``better``,
    ``equal``, ``worse`` (counts), ``fcn_better`` (bool) and ``worst`` (the largest amount by
    which FCN is worse, in p or N, and where).
    """
    tol_f = EQUAL_FORCE_FRACTION * (robot.f_max - robot.f_min)
    tol_p = P_SCALE * tol_f
    pairs: dict[str, list[tuple[str, float, float]]] = {"p": [], "force_level": []}
    for row in disturbances:
        ik, fcn = row.get("ik"), row.get("fcn")
        if not (ik and fcn and ik.get("ok") and fcn.get("ok")):
            continue
        where = f"{'disturbance' if 'p_w' in fcn else 'hold'} at {row['point']}"
        for key, label in (("p", "without payload"), ("p_w", "with payload")):
            if key in fcn and key in ik:  # a hold without payload (none can load the cables)
                pairs["p"].append((f"{where}, {label}", fcn[key], ik[key]))
        for key, label in (("f_mean", "without payload"), ("f_mean_w", "with payload")):
            if key in fcn and key in ik:
                pairs["force_level"].append(
                    (f"{where}, {label}", abs(fcn[key] - robot.f_ref), abs(ik[key] - robot.f_ref))
                )
    for row in lines:
        ik, fcn = row.get("ik"), row.get("fcn")
        if not (ik and fcn and ik.get("ok") and fcn.get("ok")):
            continue
        where = f"line to {row['point']} at {_speed(row['speed'])}"
        pairs["p"].append((where, fcn["p_mean"], ik["p_mean"]))
        pairs["force_level"].append((where, fcn["f_dev_mean"], ik["f_dev_mean"]))
    out: dict[str, Any] = {}
    for key, tol, cap in (
        ("p", tol_p, P_SCALE * (robot.f_max - robot.f_min)),
        ("force_level", tol_f, robot.f_max - robot.f_min),
    ):
        scores = [_compare(f, i, tol) for _, f, i in pairs[key]]
        better, worse = scores.count(1), scores.count(-1)
        excess = [(f - i, where) for where, f, i in pairs[key]]
        worst = max(excess, default=(0.0, None))
        out[key] = {
            "comparisons": len(scores),
            "better": better,
            "equal": scores.count(0),
            "worse": worse,
            "tolerance": tol,
            "worst_excess": max(worst[0], 0.0),
            "worst_where": worst[1] if worst[0] > tol else None,
            "fcn_better": bool(scores) and better > worse and worst[0] <= cap,
        }
    out["statement"] = _statement(robot, out)
    return out


def _statement(robot: Robot, v: Mapping[str, Any]) -> str:
    p, f = v["p"], v["force_level"]
    if not p["comparisons"]:
        return f"On {robot.name} no IK/FCN pair of runs completed: nothing to compare."

    def part(d: Mapping[str, Any], what: str, unit: str) -> str:
        text = (
            f"{what}: FCN better in {d['better']} of {d['comparisons']} comparisons, equal "
            f"(within {d['tolerance']:.3g}{unit}) in {d['equal']}, worse in {d['worse']}"
        )
        if d["worst_where"]:
            text += f" (at most by {d['worst_excess']:.3g}{unit}, {d['worst_where']})"
        return text

    both = p["fcn_better"] and f["fcn_better"]
    neither = not p["fcn_better"] and not f["fcn_better"]
    if both:
        head = f"On {robot.name}, FCN keeps p and the force level better than IK."
    elif neither:
        head = f"On {robot.name}, FCN does not keep p or the force level better than IK."
    else:
        good = "p" if p["fcn_better"] else "the force level"
        bad = "the force level" if p["fcn_better"] else "p"
        head = f"On {robot.name}, FCN keeps {good} better than IK, but not {bad}."
    return f"{head} {part(p, 'p (Eq. 12)', '')}; {part(f, '|f_bar - f_ref|', ' N')}."


def _speed(v: float) -> str:
    return "rest (static)" if v == 0 else f"{v:.3g} m/s"


# --- the study ------------------------------------------------------------------------------


def _run(fn: Callable[..., tuple[dict[str, Any], Any]], *args: Any, **kwargs: Any) -> dict:
    """A run's summary with ``ok`` True, or ``ok`` False and the error (a run the physics ends
    is a result of the study, not its end)."""
    try:
        summary, res = fn(*args, **kwargs)
    except MasterError as exc:
        return {"ok": False, "error": " ".join(str(exc).split())[:300]}
    return {"ok": True, **summary, "_result": res}


def run_study(
    settings: Settings,
    out_dir: Path | None = None,
    *,
    quick: bool = False,
    gains: str = "tuned",
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """The study of the module docstring on ``settings.robot`` (FMUs in ``settings.fmu_dir``,
    built for that robot); with ``out_dir`` also :func:`write_study_report`.

    ``gains``: ``"tuned"`` (the FCN runs use the gains tuned on this robot when their
    closed-loop check settles, else the paper's) or ``"paper"`` (the paper's, no tuning).
    Returns the JSON-friendly study: ``robot``, ``payload``, ``borders``, ``tuning``,
    ``disturbance`` (per point: ``ik``, ``fcn`` summaries), ``lines`` (per line and speed),
    ``verdict``, ``headline`` (:func:`headline`), ``wall_s``.
    """
    if gains not in ("tuned", "paper"):
        raise ValueError(f"gains must be 'tuned' or 'paper', got {gains!r}")
    log = log or (lambda msg: None)
    plan = QUICK if quick else FULL
    robot = settings.nominal
    t_wall = time.perf_counter()
    mass, mass_source = payload_mass(robot)
    points = robot_points(robot)
    if not points:
        raise ValueError(f"robot {robot.name!r} names no points ([points] in its file)")
    borders = border_lines(robot)
    weight = payload_weight_per_kg(robot)
    if mass is None:
        payload = {"mass_kg": None, "source": None, "skipped": mass_source}
        log(f"study of {robot.name}: disturbance test skipped: {mass_source}")
    else:
        payload = {"mass_kg": mass, "source": mass_source}
        log(f"study of {robot.name}: payload {mass:.4g} kg ({mass_source})")
    # N per kg of payload in the robot's degrees of freedom (zero: the plane carries it)
    payload["weight_in_dof_N_per_kg"] = weight.tolist()
    payload["carried_by_plane"] = payload_skip_reason(robot) is not None
    study: dict[str, Any] = {
        "robot": {
            "name": robot.name,
            "file": robot.source,
            "m": robot.m,
            "n": robot.n,
            "f_min": robot.f_min,
            "f_max": robot.f_max,
            "f_ref": robot.f_ref,
            "a_max": robot.trajectory_a_max,
            "home": robot_home(robot).tolist(),
            "points": {k: v.tolist() for k, v in points.items()},
        },
        "preset": settings.preset,
        "quick": quick,
        "plan": plan.__dict__,
        "payload": payload,
        "borders": borders,
    }
    fcn_params: dict[str, Any] = {}
    if gains == "tuned":
        log("study: tuning (Section 3.4) on the robot's plant")
        tuning = _tune(settings, plan, log)
        study["tuning"] = tuning
        if tuning.get("ok") and tuning["check"]["status"] == "settled":
            fcn_params = {f"Controller.{k}": float(v) for k, v in tuning["gains"].items()}
            study["gains_used"] = "tuned"
        else:
            study["gains_used"] = "paper (the tuned design did not settle in its check)"
    else:
        study["tuning"] = None
        study["gains_used"] = "paper"
    with InstancePool() as pool:
        base = replace(settings, pool=pool, progress=False)

        def for_ctrl(ctrl: str) -> Settings:
            extra = fcn_params if ctrl == "fcn" else {}
            return replace(base, parameters={**extra, **settings.parameters})

        names = list(points)[: plan.points] if plan.points else list(points)
        rows, results = [], {}
        for name in names:
            row: dict[str, Any] = {"point": name}
            for ctrl in ("ik", "fcn"):
                if mass is None:  # no payload can load the cables: the hold at the point alone
                    log(f"study: hold at {name} (no payload), {ctrl}")
                    r = _run(
                        disturbance,
                        name,
                        ctrl,
                        for_ctrl(ctrl),
                        t_place=plan.t_place,
                        t_hold=0.0,
                        t_after=0.0,
                        mass=0.0,
                    )
                    for key in _PAYLOAD_KEYS:
                        r.pop(key, None)
                    r.pop("_result", None)
                else:
                    log(f"study: disturbance at {name}, {ctrl}")
                    r = _run(
                        disturbance,
                        name,
                        ctrl,
                        for_ctrl(ctrl),
                        t_place=plan.t_place,
                        t_hold=plan.t_hold,
                        t_after=plan.t_after,
                        mass=mass,
                    )
                    results[(name, ctrl)] = r.pop("_result", None)
                note = None if r["ok"] else _outside_note(borders, name)
                if note:
                    r["note"] = note
                row[ctrl] = r
            rows.append(row)
        study["disturbance"] = rows
        inside = sorted(borders, key=lambda b: b["line_mm"])
        targets = [b["point"] for b in (inside[: plan.lines] if plan.lines else inside)]
        lines = []
        for target in targets:
            for speed in (0.0, *STUDY_SPEEDS):
                row = {"point": target, "speed": speed}
                for ctrl in ("ik", "fcn"):
                    log(f"study: line to {target} at {_speed(speed)}, {ctrl}")
                    if speed == 0.0:
                        r = _run(
                            static_line,
                            target,
                            ctrl,
                            for_ctrl(ctrl),
                            n_poses=plan.n_poses,
                            hold=plan.hold,
                            ramp=static_ramp(robot, borders, target, plan.n_poses),
                        )
                        if r["ok"]:
                            r["ramp_s"] = static_ramp(robot, borders, target, plan.n_poses)
                    else:
                        r = _run(
                            trajectory,
                            target,
                            speed,
                            ctrl,
                            for_ctrl(ctrl),
                            t_after=plan.t_after_line,
                            # the robot's own limit: what its cables can accelerate the
                            # platform by (the Mini: the paper's 27 m/s^2, Section 4.4)
                            a_max=robot.trajectory_a_max,
                        )
                    r.pop("_result", None)
                    r.pop("windows", None)
                    row[ctrl] = r
                lines.append(row)
        study["lines"] = lines
    study["verdict"] = verdict(robot, rows, lines)
    study["headline"] = headline(study)
    study["wall_s"] = time.perf_counter() - t_wall
    if out_dir is not None:
        write_study_report(study, Path(out_dir), results)
    return study


#: the disturbance summary's keys that describe the payload (left out of a hold without one)
_PAYLOAD_KEYS = (
    "f_mean_w",
    "p_w",
    "dr_mm",
    "alpha_settle_s",
    "alpha_settle_off_s",
    "ramp_s",
    "mass",
    "f_cables_w",
    "r_w_mm",
)


def _outside_note(borders: list[dict[str, Any]], point: str) -> str | None:
    """Where a run at ``point`` failed: whether the point lies beyond the wrench-feasible
    border of its line (:func:`border_lines`), as a sentence, else None."""
    for b in borders:
        if b["point"] == point and not b["inside"]:
            return (
                f"{point} lies outside the wrench-feasible workspace: the border is "
                f"{b['border_mm']:.1f} mm from home along the {b['line_mm']:.1f} mm line"
            )
    return None


def headline(study: Mapping[str, Any]) -> dict[str, Any]:
    """Per disturbance point: IK vs FCN p and f_dev (|f_bar - f_ref|, N) without and with the
    payload (None where a run failed)."""
    f_ref = study["robot"]["f_ref"]
    out = {}
    for row in study["disturbance"]:
        cell: dict[str, Any] = {}
        for ctrl in ("ik", "fcn"):
            r = row[ctrl]
            ok = r.get("ok")
            loaded = ok and "p_w" in r  # a hold without payload has no "with" figures
            cell[ctrl] = {
                "p": r["p"] if ok else None,
                "p_w": r["p_w"] if loaded else None,
                "f_dev": abs(r["f_mean"] - f_ref) if ok else None,
                "f_dev_w": abs(r["f_mean_w"] - f_ref) if loaded else None,
            }
        out[row["point"]] = cell
    return out


# --- the report -----------------------------------------------------------------------------


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{digits}g}"
    return str(v)


def write_study_report(
    study: Mapping[str, Any], out_dir: Path, results: Mapping | None = None
) -> Path:
    """``out_dir/report.md`` with its figures (``border.png``, ``disturbance.png``,
    ``disturbance_<point>.png`` for the first point's time series, ``lines.png``) and
    ``study.json``; returns the report's path."""
    from cdpr import Robot as _Robot
    from sims.experiments import figures

    out_dir.mkdir(parents=True, exist_ok=True)
    robot = (
        _Robot.from_file(study["robot"]["file"]) if Path(study["robot"]["file"]).is_file() else None
    )
    rb = study["robot"]
    figs = {}
    if robot is not None:
        figs["border"] = figures.plot_study_border(robot, study["borders"], out_dir / "border.png")
    pm = study["payload"]
    skipped = pm.get("skipped")
    if not skipped:  # a hold without payload has no "with" bars to draw
        figs["disturbance"] = figures.plot_study_disturbance(
            study["disturbance"], rb["f_ref"], out_dir / "disturbance.png"
        )
    figs["lines"] = figures.plot_study_lines(study["lines"], rb["f_ref"], out_dir / "lines.png")
    first = study["disturbance"][0]["point"] if study["disturbance"] and not skipped else None
    if results and first is not None:
        runs = {c: results.get((first, c)) for c in ("ik", "fcn")}
        runs = {c: r for c, r in runs.items() if r is not None}
        if runs:
            plan = study["plan"]
            path = out_dir / f"disturbance_{first}.png"
            figures.plot_figure7(
                runs,
                plan["t_place"],
                path,
                t_remove=plan["t_place"] + plan["t_hold"],
                ramp=0.5,
                f_ref=rb["f_ref"],
                title=f"{rb['name']}: {study['payload']['mass_kg']:.4g} kg placed and removed "
                f"at {first} (Figure 7 analogue)",
            )
            figs["series"] = path
    L = [
        f"# Study of {rb['name']}: the FCN method of Section 4 on this robot",
        "",
        f"Generated by `cdpr-fcn study --robot {rb['file']}"
        + (" --quick" if study["quick"] else "")
        + (" --gains paper" if study.get("tuning") is None else "")
        + f"` in {study.get('wall_s', 0.0):.1f} s. m = {rb['m']} cables, n = {rb['n']} DoF, "
        f"force limits {rb['f_min']:g}-{rb['f_max']:g} N, f_ref {rb['f_ref']:g} N; plant "
        f"preset `{study['preset']}`; home pose {_home_text(rb)}.",
        "",
        "## Verdict (computed from the runs below)",
        "",
        study["verdict"]["statement"],
        "",
        "## Wrench-feasible border along the lines from home (Figure 5 analogue)",
        "",
        "Platform weight only, R = I, linear program (Eqs. 3, 4).",
        "",
        "| point | line length (mm) | border from home (mm) | point inside |",
        "|---|---|---|---|",
    ]
    for b in study["borders"]:
        border = ">= frame" if b["border_mm"] is None else f"{b['border_mm']:.1f}"
        L.append(f"| {b['point']} | {b['line_mm']:.1f} | {border} | {b['inside']} |")
    if "border" in figs:
        L += ["", "![border](border.png)"]
    L += ["", "## Tuning (Section 3.4) on this robot's plant", ""]
    tuning = study.get("tuning")
    if tuning is None:
        L.append("Not run (`--gains paper`): the FCN runs use the paper's gains.")
    elif not tuning.get("ok"):
        L.append(f"The tuning failed: {tuning['error']}. The FCN runs use the paper's gains.")
    else:
        g, c = tuning["gains"], tuning["check"]
        L += [
            f"P-only step of f_ref {tuning['f_ref_step'][0]:.4g} -> "
            f"{tuning['f_ref_step'][1]:.4g} N "
            f"at home (K_p {tuning['K_p_step']:g}), "
            f"{tuning['oscillations']} oscillations, fit R² {tuning['fit_r2']:.5f}; design at "
            f"w_gc {tuning['w_gc_design']:g} rad/s, phi_m {tuning['phi_m_design']:g}°.",
            "",
            "| | K_p | K_i | K_d | T_f (ms) | gain margin (dB) | w_pc (rad/s) | phase margin (°) |",
            "|---|---|---|---|---|---|---|---|",
            f"| this robot | {g['K_p']:.4g} | {g['K_i']:.4g} | {g['K_d']:.4g} | "
            f"{g['T_f'] * 1e3:.3g} | {_fmt(tuning['gain_margin_db'], 3)} | "
            f"{_fmt(tuning['w_pc'])} | "
            f"{_fmt(tuning['phase_margin_deg'])} |",
            f"| paper (Mini) | {tuning['paper']['K_p']:.4g} | {tuning['paper']['K_i']:.4g} | "
            f"{tuning['paper']['K_d']:.4g} | – | {tuning['paper']['gain_margin_db']:.3g} | "
            f"{tuning['paper']['w_pc']:.4g} | {tuning['paper']['phi_m']:.4g} |",
            "",
            f"Closed-loop check (step with the designed gains): {c['status']}, overshoot "
            f"{_fmt(c['overshoot_pct'], 3)} %, settling (2 %) {_fmt(c['settling_time_s'], 3)} s.",
        ]
        L += [f"- warning: {w}" for w in tuning.get("warnings", ())]
    L += ["", f"FCN gains used below: {study['gains_used']}.", ""]
    L += _disturbance_section(study, "series" in figs and figs["series"].name)
    L += [
        "",
        "## Line experiments (Section 4.4, Figure 8 analogue)",
        "",
        "From home to the point: static (poses held, each measured at rest; each step no faster "
        "than a move at the acceleration limit) and at three peak speeds, accelerating at most "
        f"{study['robot'].get('a_max', 27.0):g} m/s² (the robot file's [trajectory] a_max). "
        "f_dev_mean, p_mean, p_max over the motion.",
        "",
        "| line | speed | ctrl | f_dev_mean (N) | p_mean | p_max | max pos. error (mm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in study["lines"]:
        for ctrl in ("ik", "fcn"):
            r = row[ctrl]
            if not r.get("ok"):
                L.append(
                    f"| {row['point']} | {_speed(row['speed'])} | {ctrl.upper()} | failed: "
                    f"{r['error']} ||||"
                )
                continue
            L.append(
                f"| home -> {row['point']} | {_speed(row['speed'])} | {ctrl.upper()} | "
                f"{r['f_dev_mean']:.3g} | {r['p_mean']:.4g} | {r['p_max']:.4g} | "
                f"{_fmt(r['pos_err_max_mm'], 3)} |"
            )
    L += ["", "![lines](lines.png)", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(L))
    (out_dir / "study.json").write_text(json.dumps(_jsonable(study), indent=1) + "\n")
    return path


def _disturbance_section(study: Mapping[str, Any], series: str | bool) -> list[str]:
    """The report's disturbance section: the payload test, or, when no payload can load the
    cables, the reason and the hold at each point without one."""
    rb, pm, plan = study["robot"], study["payload"], study["plan"]
    f_ref = rb["f_ref"]
    if pm.get("skipped"):
        L = [
            "## Disturbance test (Section 4.3): not informative on this robot, skipped",
            "",
            f"No payload placed: {pm['skipped']} (give `[study] payload_mass` in the robot "
            "file to run it anyway). Instead each point is held without payload and measured "
            f"over the 0.5 s before {plan['t_place']:g} s: p (Eq. 12), f̄ (mean force, Eq. 20), "
            "f_dev = |f̄ - f_ref|.",
            "",
            "| point | ctrl | p | f̄ (N) | f_dev (N) |",
            "|---|---|---|---|---|",
        ]
        for row in study["disturbance"]:
            for ctrl in ("ik", "fcn"):
                r = row[ctrl]
                if not r.get("ok"):
                    L.append(f"| {row['point']} | {ctrl.upper()} | failed: {_failure(r)} |||")
                    continue
                L.append(
                    f"| {row['point']} | {ctrl.upper()} | {r['p']:.4g} | {r['f_mean']:.4g} | "
                    f"{abs(r['f_mean'] - f_ref):.3g} |"
                )
        return L
    L = [
        "## Disturbance test (Section 4.3, Table 2 analogue)",
        "",
        f"Payload {pm['mass_kg']:.4g} kg ({pm['source']}), ramped on over 0.5 s at "
        f"{plan['t_place']:g} s, removed {plan['t_hold']:g} s later. p, f̄ "
        "(mean force, Eq. 20) are means over the 0.5 s before placing (without) and before "
        "removing (with the payload); f_dev = |f̄ - f_ref|; Δr the platform's displacement.",
    ]
    runs = [row[c] for row in study["disturbance"] for c in ("ik", "fcn") if row[c].get("ok")]
    if pm.get("carried_by_plane") and runs:
        df = max(abs(r["f_mean_w"] - r["f_mean"]) for r in runs)
        dr = max(r["dr_mm"] for r in runs)
        L += [
            "",
            f"Gravity has no component in this robot's degrees of freedom (a payload adds "
            f"{_fmt_pose(pm['weight_in_dof_N_per_kg'])} N per kg there): the plane carries the "
            f"weight. Measured over the runs below: the mean force changed by at most "
            f"{df:.3g} N and the platform moved at most {dr:.3g} mm with the payload.",
        ]
    L += [
        "",
        "| point | ctrl | p | p_w | f̄ (N) | f̄_w (N) | f_dev (N) | f_dev_w (N) | Δr (mm) | "
        "α settles (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in study["disturbance"]:
        for ctrl in ("ik", "fcn"):
            r = row[ctrl]
            if not r.get("ok"):
                L.append(f"| {row['point']} | {ctrl.upper()} | failed: {_failure(r)} |||||||")
                continue
            L.append(
                f"| {row['point']} | {ctrl.upper()} | {r['p']:.4g} | {r['p_w']:.4g} | "
                f"{r['f_mean']:.4g} | {r['f_mean_w']:.4g} | {abs(r['f_mean'] - f_ref):.3g} | "
                f"{abs(r['f_mean_w'] - f_ref):.3g} | {r['dr_mm']:.3g} | "
                f"{_fmt(r['alpha_settle_s'], 3)} |"
            )
    L += ["", "![disturbance](disturbance.png)"]
    if series:
        L += ["", f"![time series]({series})"]
    return L


def _failure(r: Mapping[str, Any]) -> str:
    """A failed run's error, with the note on the point's border where there is one."""
    return f"{r['error']} ({r['note']})" if r.get("note") else str(r["error"])


def _home_text(rb: Mapping[str, Any]) -> str:
    """The home pose as the robot moves: [x, y, z, a, b, c], or a planar robot's (x, y, theta)
    (the spatial pose's rows 0, 1, 5: cdpr.Robot.dof_index) with the plane named."""
    home = rb["home"]
    if rb["n"] == 3 and len(home) == 6:
        return f"(x, y, theta) = {_fmt_pose([home[0], home[1], home[5]])} (planar, z = 0)"
    return _fmt_pose(home)


def _fmt_pose(pose: list[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in pose) + "]"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj
