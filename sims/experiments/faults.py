"""``cdpr-fcn run faults``: each fault CdprPlant.fmu injects, at a held pose, under FCN and, for
comparison, under IK (docs/faults.md).

At each position (the robot's points r0 and r1; any named point or coordinates) the platform
starts at rest, the controller settles, and at :data:`T_FAULT` the fault starts on one cable
(:data:`DEFAULT_CABLE`); a sensor fault ends :data:`FAULT_S` later, a broken cable stays
broken. Four runs per fault and position: FCN and IK with the fault, and (once per position) FCN
and IK without it. Per fault and position the row holds:

* ``detected``, ``detect_s``: whether the FCN controller's ``fault`` output went non-zero after
  the onset, and how long after it (s; None if not);
* ``f_max``, ``f_max_ik``: the largest true cable force (``Plant.f_true``) from the onset to
  the end, under FCN and under IK with the same fault (N); ``f_max_free``: the same in the
  fault-free FCN run (FCN's own stationary forces can lie above IK's: then the force target
  is missed whatever the fault does);
* ``disp_mm``, ``disp_ik_mm``: the largest distance of the platform from where the fault-free
  run of the same controller has it at the same time (mm);
* ``fell_back``: ``fcn_active`` went false; ``recovered``: FCN active again and no fault at
  the end (None for a broken cable, which does not heal);
* ``dl_step_mm``: the largest change of a commanded length in one cycle after the onset (the
  pose is held, so it is the change of Delta l), beside ``dl_step_max_mm`` = dl_rate_max T;
* ``targets``: the issue's targets, each True/False: detected within :data:`DETECT_S`, f_max
  <= f_max_ik + :data:`FORCE_MARGIN_N`, disp_mm <= disp_ik_mm + :data:`DISP_MARGIN_MM`,
  recovery (sensor faults) with dl_step_mm <= dl_step_max_mm.

Nothing here is fitted: every figure is read off the runs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cdpr.kinematics import inverse_kinematics
from fcn_fmu.supervisor import SupervisorParams
from sims.cosim.master import Result
from sims.experiments.scenarios import Settings, pose_of, run_parameters, run_system, save_run

__all__ = [
    "FAULTS",
    "SENSOR_FAULTS",
    "POSITIONS",
    "T_FAULT",
    "FAULT_S",
    "T_END",
    "DEFAULT_CABLE",
    "DETECT_S",
    "FORCE_MARGIN_N",
    "DISP_MARGIN_MM",
    "FaultCase",
    "fault_cases",
    "run_faults",
    "faults_table",
]

#: the faults, in the order of the table (CdprPlant.fmu's fault_type)
FAULTS = ("stuck", "dead", "offset", "drift", "noisy", "saturate", "break")
SENSOR_FAULTS = FAULTS[:-1]
POSITIONS = ("r0", "r1")
# the controller settles from the IK state in about 1 s (FCN's alpha at r1); 2 s leave margin
T_FAULT = 2.0
FAULT_S = 0.5
# recovery needs t_recover (0.5 s) without a cause and t_fallback (0.1 s) of blending in
T_END = 4.0
DEFAULT_CABLE = 1
#: the issue's targets
DETECT_S = 0.05
FORCE_MARGIN_N = 2.0
DISP_MARGIN_MM = 0.5


@dataclass(frozen=True)
class FaultCase:
    """One injected fault: CdprPlant.fmu's ``fault_type`` and ``fault_value`` (its unit)."""

    name: str
    value: float = 0.0
    unit: str = ""

    def parameters(self, cable: int) -> dict[str, Any]:
        """The plant's fault parameters for this case on ``cable``, from :data:`T_FAULT`."""
        p: dict[str, Any] = {
            "Plant.fault_type": self.name,
            "Plant.fault_cable": cable,
            "Plant.fault_t_start": T_FAULT,
            "Plant.fault_value": self.value,
        }
        if self.name != "break":
            p["Plant.fault_t_end"] = T_FAULT + FAULT_S
        return p


def fault_cases(settings: Settings) -> list[FaultCase]:
    """The faults of :data:`FAULTS` with magnitudes from the robot's force range (f_max -
    f_min = 15 N on the Mini).

    ASSUMPTIONS (the faults' sizes; no measurement of a real robot's faults behind them):
    offset 2/3 of the range (10 N on the Mini: a load cell's zero shifted by an overload);
    drift 4/3 of the range per second (20 N/s: an amplifier failing, not the slow thermal
    drift of N per hour, which is neither detectable in 50 ms nor harmful in it); noise of
    standard deviation 1/5 of the range (3 N: a loose shield or connector); saturation at the
    controller's f_plausible_max (its default 4 f_max: the load cell's full scale).
    """
    robot = settings.nominal
    span = robot.f_max - robot.f_min
    full_scale = _supervisor(settings).f_plausible_max
    values = {
        "offset": (2.0 / 3.0 * span, "N"),
        "drift": (4.0 / 3.0 * span, "N/s"),
        "noisy": (span / 5.0, "N"),
        "saturate": (full_scale, "N"),
    }
    return [FaultCase(name, *values.get(name, (0.0, ""))) for name in FAULTS]


def _supervisor(settings: Settings) -> SupervisorParams:
    """The controller's supervisor as these runs set it (its defaults, then --set values)."""
    robot = settings.nominal
    l_home = inverse_kinematics(robot, robot.spatial_pose(robot.home), "pulley").l
    sup = SupervisorParams.defaults(robot, l_home)
    changes = {
        k.partition(".")[2]: v
        for k, v in settings.parameters.items()
        if k.startswith("Controller.") and k.partition(".")[2] in sup.__dataclass_fields__
    }
    return replace(sup, **changes)


def _hold(settings: Settings, controller: str, x: np.ndarray, extra: dict[str, Any]) -> Result:
    params = run_parameters(settings, controller, x)
    for i, v in enumerate(x, start=1):
        params[f"Trajectory.x_goal[{i}]"] = float(v)
    params.update(extra)
    res, _ = run_system(settings, params, T_END)
    return res


def _after(res: Result, t0: float) -> np.ndarray:
    return res.time >= t0 - 1e-9


def _row(
    case: FaultCase,
    position: str,
    runs: dict[str, Result],
    sup: SupervisorParams,
    T: float,
    cable: int,
) -> dict[str, Any]:
    fcn, ik, fcn0, ik0 = runs["fcn"], runs["ik"], runs["fcn_free"], runs["ik_free"]
    w = _after(fcn, T_FAULT)
    fault = fcn["Controller.fault"][w]
    t = fcn.time[w]
    hit = np.flatnonzero(fault != 0)
    detect_s = float(t[hit[0]] - T_FAULT) if hit.size else None
    active = fcn["Controller.fcn_active"][w]

    def disp(a: Result, b: Result) -> float:
        ra, rb = a.vector("Plant", "r")[w], b.vector("Plant", "r")[w]
        return float(np.linalg.norm(ra - rb, axis=1).max() * 1e3)

    l_cmd = fcn.vector("Controller", "l_cmd")[w]
    dl_step = float(np.abs(np.diff(l_cmd, axis=0)).max()) if len(l_cmd) > 1 else 0.0
    recovered = None
    if case.name != "break":
        recovered = bool(active[-1] != 0 and fault[-1] == 0)
    row = {
        "fault": case.name,
        "position": position,
        "cable": cable,
        "t_fault_s": T_FAULT,
        "fault_s": None if case.name == "break" else FAULT_S,
        "value": case.value,
        "unit": case.unit,
        "detected": bool(hit.size),
        "detect_s": detect_s,
        "f_max": float(fcn.vector("Plant", "f_true")[w].max()),
        "f_max_ik": float(ik.vector("Plant", "f_true")[w].max()),
        "f_max_free": float(fcn0.vector("Plant", "f_true")[w].max()),
        "disp_mm": disp(fcn, fcn0),
        "disp_ik_mm": disp(ik, ik0),
        "fell_back": bool(np.any(active == 0)),
        "recovered": recovered,
        "dl_step_mm": dl_step * 1e3,
        "dl_step_max_mm": sup.dl_rate_max * T * 1e3,
    }
    targets = {
        "detect": case.name == "break" or (detect_s is not None and detect_s <= DETECT_S),
        "force": row["f_max"] <= row["f_max_ik"] + FORCE_MARGIN_N,
        "disp": row["disp_mm"] <= row["disp_ik_mm"] + DISP_MARGIN_MM,
        "recovery": case.name == "break"
        or (bool(recovered) and row["dl_step_mm"] <= row["dl_step_max_mm"] * (1 + 1e-9)),
    }
    row["targets"] = targets
    row["met"] = all(targets.values())
    return row


def run_faults(
    settings: Settings | None = None,
    *,
    positions: tuple[str, ...] = POSITIONS,
    faults: tuple[str, ...] = FAULTS,
    cable: int = DEFAULT_CABLE,
    out_dir: Path | None = None,
    log: Any = None,
) -> dict[str, Any]:
    """Every fault of ``faults`` at every position, under FCN and IK (module docstring).

    Returns ``{"faults": [row, ...]}``: one row per fault and position (module docstring),
    each with its ``cable``, ``t_fault_s`` and ``fault_s`` (None for a broken cable).
    """
    settings = settings or Settings()
    robot = settings.nominal
    if not 1 <= cable <= robot.m:
        raise ValueError(f"cable must be 1..{robot.m} (robot {robot.name!r}), got {cable}")
    unknown = [f for f in faults if f not in FAULTS]
    if unknown:
        raise ValueError(f"unknown fault(s) {unknown}: choose from {', '.join(FAULTS)}")
    sup = _supervisor(settings)
    cases = [c for c in fault_cases(settings) if c.name in faults]
    rows = []
    for position in positions:
        x = pose_of(position, robot)
        free = {c: _hold(settings, c, x, {}) for c in ("fcn", "ik")}
        for case in cases:
            runs = {"fcn_free": free["fcn"], "ik_free": free["ik"]}
            for c in ("fcn", "ik"):
                runs[c] = _hold(settings, c, x, case.parameters(cable))
                save_run(out_dir, f"fault_{case.name}_{position}_{c}", runs[c], {})
            row = _row(case, position, runs, sup, robot.cycle_time, cable)
            rows.append(row)
            if log is not None:
                d = row["detect_s"]
                log(
                    f"fault {case.name} at {position}: detected "
                    f"{'no' if d is None else f'after {d * 1e3:.0f} ms'}, f_max "
                    f"{row['f_max']:.2f} N (IK {row['f_max_ik']:.2f}), disp "
                    f"{row['disp_mm']:.3f} mm (IK {row['disp_ik_mm']:.3f})"
                )
    return {"faults": rows}


def _cell(v: Any, fmt: str = "{:.2f}") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return fmt.format(v)


def faults_table(result: dict[str, Any]) -> str:
    """The Markdown table of :func:`run_faults`' rows, with the targets each row meets."""
    lines = [
        "| fault | at | detected after | f_max (IK; FCN fault-free) N | disp (IK) mm | fell back "
        "| recovered | max step of l_cmd mm | targets |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["faults"]:
        missed = [k for k, ok in r["targets"].items() if not ok]
        size = f" {r['value']:.3g} {r['unit']}" if r["unit"] else ""
        detect = "not detected" if r["detect_s"] is None else f"{r['detect_s'] * 1e3:.0f} ms"
        lines.append(
            f"| {r['fault']}{size} | {r['position']} | {detect} | {r['f_max']:.2f} "
            f"({r['f_max_ik']:.2f}; {r['f_max_free']:.2f}) | {r['disp_mm']:.3f} "
            f"({r['disp_ik_mm']:.3f}) | "
            f"{_cell(r['fell_back'])} | {_cell(r['recovered'])} | {r['dl_step_mm']:.4f} "
            f"(<= {r['dl_step_max_mm']:.4f}) | "
            f"{'met' if not missed else 'missed: ' + ', '.join(missed)} |"
        )
    return "\n".join(lines)
