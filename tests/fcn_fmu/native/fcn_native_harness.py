"""Run controller FMUs (FcnController.fmu, FcnControllerNative.fmu) in fmpy on identical input
sequences, and the same sequence through fcn_fmu.algorithm.FcnController.

Used by the native FMU's equivalence tests here; the closed-loop equivalence of the integration
phase can drive both FMUs with the same :class:`Inputs` through :func:`run_controller_fmu`.

Every run instantiates with a logger that records the FMU's messages (fmpy's logger proxy
formats printf-style messages of C FMUs), so a failing call can be asserted on its message.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Inputs",
    "Opened",
    "motion_inputs",
    "open_slave",
    "run_controller_fmu",
    "run_algorithm",
    "input_names",
    "output_names",
    "max_abs_differences",
    "assert_equivalent",
    "closed_loop_forces",
    "closed_loop_run",
    "TOLERANCES",
    "FMI_ERROR",
]

FMI_ERROR = 3


@dataclass
class Inputs:
    """Input sequence: row k is applied at t_k = k h for the step from t_k to t_(k+1)."""

    x_des: np.ndarray  # (n, 6): m, rad
    f: np.ndarray  # (n, m): N
    f_ref: np.ndarray  # (n,): N

    @property
    def steps(self) -> int:
        return self.x_des.shape[0]

    def row(self, k: int) -> list[float]:
        """The 6 + m + 1 input values of step k, in input_names order."""
        return [*self.x_des[k], *self.f[k], float(self.f_ref[k])]


ROBOTS = Path(__file__).resolve().parent / "robots"
TEST_ROBOTS = {"seven": ROBOTS / "seven_cable.toml", "twelve": ROBOTS / "twelve_cable.toml"}
"""Robot files for the native FMU's any-m tests (test fixtures, not shipped robots)."""


def input_names(m: int) -> list[str]:
    return [f"x_des[{i}]" for i in range(1, 7)] + [f"f[{i}]" for i in range(1, m + 1)] + ["f_ref"]


def output_names(m: int, k: int) -> list[str]:
    return (
        [f"l_cmd[{i}]" for i in range(1, m + 1)]
        + [f"alpha[{i}]" for i in range(1, k + 1)]
        + [f"beta[{i}]" for i in range(1, k + 1)]
        + ["p", "f_mean", "alpha_norm", "beta_norm", "fcn_gain"]
    )


def motion_inputs(steps: int, dt: float, m: int = 8, *, f_ref: float = 17.5) -> Inputs:
    """x_des(t): a 3-D motion with rotations inside the IPAnema Mini's workspace; f(t): forces
    around f_ref whose swing rises from 3 N to 12 N and falls back every 0.2 s, so that they
    stay inside [10, 25] N half of the time (p = 1) and leave it the other half (p > 1). The
    swing changes smoothly (under 0.6 N per 1 ms cycle): a step in it would be a jump that the
    fault supervisor answers with its fallback, and the runs would not test plain FCN."""
    t = np.arange(steps) * dt
    x = np.zeros((steps, 6))
    x[:, 0] = 0.05 * np.sin(2 * np.pi * 2.0 * t)
    x[:, 1] = -0.03 * t + 0.02 * np.sin(2 * np.pi * 1.3 * t)
    x[:, 2] = 0.02 * (1 - np.cos(2 * np.pi * 3.0 * t))
    x[:, 3] = 0.05 * np.sin(2 * np.pi * 0.7 * t)
    x[:, 4] = 0.03 * t
    x[:, 5] = -0.1 * np.sin(2 * np.pi * t)
    swing = 7.5 - 4.5 * np.cos(2 * np.pi * 5.0 * t)
    f = f_ref + swing[:, None] * np.sin(2 * np.pi * 5.0 * t[:, None] + 0.7 * np.arange(m))
    return Inputs(x, f, np.full(steps, f_ref))


@dataclass
class Opened:
    """An instantiated FMU: the fmpy slave, variables by name, types by name, log messages."""

    slave: Any
    vr: dict[str, int]
    types: dict[str, str]
    step_size: float
    messages: list[tuple[int, str]] = field(default_factory=list)
    _keep: list[Any] = field(default_factory=list)

    def errors(self) -> list[str]:
        """Messages logged with status fmi2Error or worse."""
        return [text for status, text in self.messages if status >= FMI_ERROR]

    def set(self, values: dict[str, Any]) -> None:
        """Set variables by name, each with the setter of its type."""
        for name, value in values.items():
            if name not in self.vr:
                raise KeyError(f"the FMU has no variable {name!r}")
            kind, ref = self.types[name], [self.vr[name]]
            if kind == "Real":
                self.slave.setReal(ref, [float(value)])
            elif kind == "Boolean":
                self.slave.setBoolean(ref, [bool(value)])
            elif kind == "Integer":
                self.slave.setInteger(ref, [int(value)])
            else:
                self.slave.setString(ref, [str(value)])

    def real(self, names: list[str]) -> list[float]:
        return self.slave.getReal([self.vr[n] for n in names])


def _callbacks(messages: list[tuple[int, str]]) -> Any:
    """The master's FMI callbacks, logging (status, message) into ``messages``."""
    from sims.cosim.master import fmi2_callbacks

    return fmi2_callbacks(
        lambda name, status, category, message: messages.append((status, message))
    )


@contextmanager
def open_slave(fmu: Path, unzip_dir: Path, name: str = "inst") -> Iterator[Opened]:
    """Instantiate ``fmu`` (extracted into ``unzip_dir``) with a recording logger; frees it."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(fmu), unzipdir=str(unzip_dir)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    opened = Opened(
        slave,
        {v.name: v.valueReference for v in md.modelVariables},
        {v.name: v.type for v in md.modelVariables},
        float(md.defaultExperiment.stepSize),
    )
    callbacks = _callbacks(opened.messages)
    opened._keep.append(callbacks)
    slave.instantiate(callbacks=callbacks, loggingOn=True)
    try:
        yield opened
    finally:
        slave.freeInstance()


def run_controller_fmu(
    fmu: Path,
    inputs: Inputs,
    unzip_dir: Path,
    *,
    step_size: float | None = None,
    parameters: dict[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    """Run a controller FMU over ``inputs``: set parameters, initialize with row 0, then for
    every row k set the inputs, fmi2DoStep(t_k, h), read the outputs.

    Returns {output name: (n,) array} (the outputs after each step) plus "init" ((len outputs,)
    array of the outputs right after initialization).
    """
    with open_slave(fmu, unzip_dir) as fmu_:
        m = inputs.f.shape[1]
        k = sum(1 for n in fmu_.vr if n.startswith("alpha["))
        names_in, names_out = input_names(m), output_names(m, k)
        refs_in = [fmu_.vr[n] for n in names_in]
        h = fmu_.step_size if step_size is None else step_size
        fmu_.slave.setupExperiment(startTime=0.0)
        fmu_.set(parameters or {})
        fmu_.slave.enterInitializationMode()
        fmu_.slave.setReal(refs_in, inputs.row(0))
        fmu_.slave.exitInitializationMode()
        out = {"init": np.array(fmu_.real(names_out))}
        rows = np.empty((inputs.steps, len(names_out)))
        for step in range(inputs.steps):
            fmu_.slave.setReal(refs_in, inputs.row(step))
            fmu_.slave.doStep(currentCommunicationPoint=step * h, communicationStepSize=h)
            rows[step] = fmu_.real(names_out)
        fmu_.slave.terminate()
    out.update({name: rows[:, i] for i, name in enumerate(names_out)})
    return out


def run_algorithm(
    inputs: Inputs, *, cycles_per_step: int = 1, robot: Any = None, **controller_args: Any
) -> dict[str, np.ndarray]:
    """The same sequence through fcn_fmu.algorithm.FcnController (``robot``, default the
    IPAnema Mini): each input row held for ``cycles_per_step`` cycles; outputs of the last
    cycle of each row."""
    from cdpr import ipanema_mini
    from fcn_fmu.algorithm import FcnController
    from fcn_fmu.native.interface import python_interface

    robot = ipanema_mini() if robot is None else robot
    # the FMUs' start values where the algorithm's defaults differ (T_f: 2 ms in the slave)
    starts = {v.name: v.start for v in python_interface()}
    controller_args.setdefault("T_f", float(starts.get("T_f", 0.0)))
    controller = FcnController(robot, **controller_args)
    m, k = robot.m, robot.m - robot.n
    rows = np.empty((inputs.steps, len(output_names(m, k))))
    for step in range(inputs.steps):
        for _ in range(cycles_per_step):
            o = controller.step(inputs.x_des[step], inputs.f[step], float(inputs.f_ref[step]))
        rows[step] = [
            *o.l_cmd, *o.alpha, *o.beta, o.p, o.f_mean, o.alpha_norm, o.beta_norm, o.fcn_gain
        ]  # fmt: skip
    return {name: rows[:, i] for i, name in enumerate(output_names(m, k))}


def max_abs_differences(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, float]:
    """Largest |a - b| per output group (l_cmd, alpha, beta, p, f_mean, norms)."""
    groups: dict[str, float] = {}
    for name, values in a.items():
        if name == "init" or name not in b:
            continue
        group = name.split("[")[0]
        diff = float(np.max(np.abs(values - b[name])))
        groups[group] = max(groups.get(group, 0.0), diff)
    return groups


# Open loop, native against the Python reference (test_native_equivalence's docstring): l_cmd
# within 1e-12 m, alpha and beta within 1e-9 N, p and f_mean within 1e-12; fcn_gain (the gain
# of Algorithm 2, dimensionless, 1 .. about 10 on these runs) within 1e-9.
TOLERANCES = {"l_cmd": 1e-12, "alpha": 1e-9, "beta": 1e-9, "p": 1e-12, "f_mean": 1e-12}
TOLERANCES |= {"alpha_norm": 1e-9, "beta_norm": 1e-9, "fcn_gain": 1e-9}


def assert_equivalent(native: dict, python: dict, label: str) -> dict[str, float]:
    """Assert every output group of two runs within :data:`TOLERANCES`; the differences."""
    diff = max_abs_differences(native, python)
    print(f"{label}: max |native - python| = {diff}")
    assert set(TOLERANCES) <= set(diff)
    for group, tol in TOLERANCES.items():
        assert diff[group] <= tol, f"{label}: {group} differs by {diff[group]:.3g} > {tol}"
    return diff


def closed_loop_forces(
    robot: Any,
    plant: Any,
    x: np.ndarray,
    fmu: Path | None,
    unzip: Path,
    params: dict[str, float],
    T_f: float,
) -> np.ndarray:
    """The controller (the FMU in fmpy, or the Python algorithm with T_f for None) and ``plant``
    in a loop at the robot's cycle time along the desired poses ``x`` (steps, 6); the plant's
    cable forces, (steps, m)."""
    return closed_loop_run(robot, plant, x, fmu, unzip, params, T_f)["f"]


def closed_loop_run(
    robot: Any,
    plant: Any,
    x: np.ndarray,
    fmu: Path | None,
    unzip: Path,
    params: dict[str, Any],
    T_f: float,
    **algorithm_args: Any,
) -> dict[str, np.ndarray]:
    """:func:`closed_loop_forces` with the controller's diagnostics: {"f": the plant's cable
    forces (steps, m), "fcn_gain", "beta_norm": the controller's outputs of each cycle
    (steps,)}. ``params``: the FMU's parameters; ``algorithm_args``: the Python algorithm's
    (FcnController keywords, e.g. gain_normalization=True)."""
    from fcn_fmu.algorithm import FcnController

    steps, m, dt = len(x), robot.m, robot.cycle_time
    forces = np.empty((steps, m))
    diagnostics = np.empty((steps, 2))
    if fmu is None:
        controller = FcnController(robot, T_f=T_f, **algorithm_args)
        for n in range(steps):
            o = controller.step(x[n], plant.f.copy(), robot.f_ref)
            plant.l_cmd = o.l_cmd
            plant.step(dt)
            forces[n] = plant.f
            diagnostics[n] = o.fcn_gain, o.beta_norm
        return {"f": forces, "fcn_gain": diagnostics[:, 0], "beta_norm": diagnostics[:, 1]}
    with open_slave(fmu, unzip) as inst:
        ins = [inst.vr[f"x_des[{i}]"] for i in range(1, 7)]
        ins += [inst.vr[f"f[{i}]"] for i in range(1, m + 1)]
        outs = [inst.vr[f"l_cmd[{i}]"] for i in range(1, m + 1)]
        outs += [inst.vr["fcn_gain"], inst.vr["beta_norm"]]
        inst.slave.setupExperiment(startTime=0.0)
        inst.set(params)
        inst.slave.enterInitializationMode()
        inst.slave.setReal(ins, [*x[0], *plant.f])
        inst.slave.exitInitializationMode()
        for n in range(steps):
            inst.slave.setReal(ins, [*x[n], *plant.f])
            inst.slave.doStep(currentCommunicationPoint=n * dt, communicationStepSize=dt)
            values = np.array(inst.slave.getReal(outs))
            plant.l_cmd = values[:m]
            plant.step(dt)
            forces[n] = plant.f
            diagnostics[n] = values[m:]
    return {"f": forces, "fcn_gain": diagnostics[:, 0], "beta_norm": diagnostics[:, 1]}
