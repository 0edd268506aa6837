"""SSP archives of the project's systems, and running them in FMPy's own SSP simulator.

An SSP archive (System Structure and Parameterization, SSP 1.0) is a zip with the system
description ``SystemStructure.ssd`` at its root and the FMUs it references in ``resources/``;
the project's ``.ssd`` files already name their components ``resources/<Model>.fmu``.
:func:`write_ssp` packs one; ``cdpr-fcn build`` writes ``build/fmus/CdprFcn.ssp`` with it (the
closed loop of :data:`sims.cosim.loops.FCN_LOOP_SSD` with Trajectory.fmu, FcnController.fmu and
CdprPlant.fmu inside).

FMPy's SSP simulator (``fmpy.ssp.simulation.simulate_ssp``, fmpy 0.3.32) is a master this
project did not write. It is also fixed-step Jacobi -- every component steps with the inputs
from the previous communication point -- but it differs from :mod:`sims.cosim.master` in three ways
that matter here (read from its source):

1. It sets every connector to ``0.0`` before instantiating the FMUs and feeds those values as
   inputs in the FIRST step; it has no initialization propagation (:mod:`sims.cosim.master` leaves
   initialization component by component along the connections and starts from the initial
   outputs). The plant rightly rejects ``l_cmd = 0`` (``PlantInputError: input 'l_cmd' must be
   > 0 m``), so the unmodified simulator cannot run CdprFcn past ``t = 0``. With
   ``initial_inputs="start"`` (the default of :func:`simulate_fmpy`), the one adaptation made
   here, fmpy's ``instantiate_fmu`` is wrapped for the duration of the call so that after fmpy
   has initialized a component its input connectors hold the FMU's ``start`` values instead of
   ``0.0`` (what an SSP master without initialization propagation would naturally use);
   fmpy's code is otherwise called as it is. ``initial_inputs="zero"`` runs fmpy untouched.
2. It applies no ``ParameterBindings`` of the ``.ssd`` unless it is given a ``ParameterSet``,
   and its ``set_value`` cannot set String variables (``Unsupported type: String``) and turns
   every non-empty SSV Boolean text, ``"false"`` included, into True. :func:`parameter_set`
   builds the set from the bindings with typed values and returns the String bindings it had
   to leave out; for CdprFcn that is ``Plant.preset = "table2"``, so under fmpy the plant runs
   with its default preset. :func:`compare_with_master` gives the project's master the same
   values, so that both masters run the same system.
3. Its result row labelled ``t_k`` holds the connector values after the step from ``t_k``, i.e.
   at ``t_k + h``; :mod:`sims.cosim.master` labels values with the time they belong to. The
   comparison shifts fmpy's rows by one step. Its time is accumulated (``time += step``), so
   the communication points differ from ``k * h`` by rounding (about 1e-16 s).

Because of point 1 the two masters see different inputs only in the first step: the
controller gets its ``f`` start values (17.5 N) instead of the plant's initial forces, the plant
its ``l_cmd`` start values (the inverse kinematics at the start pose, equal to the controller's
initial command here) instead of that command. From the second step on the exchange is the
same. Measured (tests/third_party/test_ssp_archive.py, 1 s at 1 ms): as packaged, every output
agrees to 4e-11 N / 3e-16 m (the plant's initial forces have the same nullspace component as
17.5 N, so the first FCN correction hardly differs); with cables 10 % stiffer than modelled
(``Plant.k_c_rel = 0.1``) the first steps differ by up to 0.19 N, decaying to 1e-7 N after
0.5 s.

pythonfmu caveat: ``simulate_ssp`` extracts every FMU into a fresh temporary folder and deletes
it at the end. :func:`sims.cosim.master.extracted` keeps its extractions for the process lifetime
because a segfault was seen when a pythonfmu FMU was instantiated again after its first
extraction folder was deleted; for this module that was re-checked (fmpy 0.3.32, pythonfmu
0.7.0 behind the project's shim): three :func:`simulate_fmpy` runs of CdprFcn.ssp in one
process ran and gave the same numbers. Not reproduced, then, but not ruled out either, and
the interpreter keeps the modules of the first extraction in ``sys.modules``; so the
comparison runs fmpy's simulator in a process of its own: :func:`simulate_fmpy_subprocess`, or
``python -m sims.cosim.ssp ARCHIVE --stop-time T --out result.npy``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "SSD_NAME",
    "SSP_CHECKS",
    "SspError",
    "Comparison",
    "write_ssp",
    "validate_ssp",
    "ssp_sources",
    "parameter_set",
    "simulate_fmpy",
    "simulate_fmpy_subprocess",
    "compare_with_master",
    "main",
]

SSD_NAME = "SystemStructure.ssd"  # the root system description of an SSP archive (SSP 1.0)
_SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_FIXED_DATE = (2020, 1, 1, 0, 0, 0)  # zip entry times: the same inputs give the same archive


class SspError(RuntimeError):
    """An SSP archive cannot be written, or a run of it failed."""


def _sources(ssd_text: bytes) -> list[str]:
    root = ET.fromstring(ssd_text)
    return [c.get("source", "") for c in root.iter(f"{{{_SSD_NS}}}Component")]


def write_ssp(ssd: str | Path, fmus: Iterable[str | Path], out: str | Path) -> Path:
    """Pack ``ssd`` as ``SystemStructure.ssd`` and the FMUs its components use into ``out``.

    Every component ``source`` must be ``resources/<file>.fmu`` with ``<file>.fmu`` among
    ``fmus`` (matched by file name); FMUs the system does not reference are not packed. The
    ``.ssd`` is checked against the SSP schema with fmpy's validator first.
    """
    from fmpy.ssp.ssd import validate_tree
    from lxml import etree

    ssd = Path(ssd)
    text = ssd.read_bytes()
    try:
        validate_tree(etree.fromstring(text), "SystemStructureDescription.xsd")
    except Exception as exc:  # fmpy raises a bare Exception with the schema messages
        raise SspError(f"{ssd} is not a valid SSP System Structure Description: {exc}") from None
    available = {Path(p).name: Path(p) for p in fmus}
    members: dict[str, Path] = {}
    for source in _sources(text):
        folder, _, name = source.rpartition("/")
        if folder != "resources" or not name.endswith(".fmu"):
            raise SspError(f"{ssd}: component source {source!r} is not resources/<name>.fmu")
        if name not in available or not available[name].is_file():
            raise SspError(f"{ssd} needs {name}, which is not among the FMUs given")
        members[source] = available[name]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w") as zf:
        info = zipfile.ZipInfo(SSD_NAME, _FIXED_DATE)
        info.compress_type = zipfile.ZIP_DEFLATED
        zf.writestr(info, text)
        for arcname, path in sorted(members.items()):
            info = zipfile.ZipInfo(arcname, _FIXED_DATE)
            info.compress_type = zipfile.ZIP_STORED  # an FMU is a zip already
            zf.writestr(info, path.read_bytes())
    os.replace(tmp, out)
    return out


SSP_CHECKS = "SSD schema (fmpy), fmpy read_ssd, every component's FMU in resources/"


def validate_ssp(ssp: str | Path) -> list[str]:
    """The problems of an SSP archive (empty: valid): :data:`SSP_CHECKS`.

    The ``SystemStructure.ssd`` is checked against the SSP 1.0 schema and parsed by fmpy's SSP
    reader (as fmpy's SSP simulator reads it), and every component's ``source`` must be a member
    of the archive that is itself a zip (an FMU).
    """
    from fmpy.ssp.ssd import read_ssd, validate_tree
    from lxml import etree

    try:
        with zipfile.ZipFile(ssp) as zf:
            text = zf.read(SSD_NAME)
            members = set(zf.namelist())
            nested = {n: zipfile.is_zipfile(zf.open(n)) for n in members if n.endswith(".fmu")}
    except (OSError, KeyError, zipfile.BadZipFile) as exc:
        return [f"{ssp}: not an SSP archive with {SSD_NAME}: {exc}"]
    problems = []
    try:
        validate_tree(etree.fromstring(text), "SystemStructureDescription.xsd")
        read_ssd(str(ssp), validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions with the schema messages
        problems.append(f"{SSD_NAME}: {' '.join(str(exc).split())}")
    for source in _sources(text):
        if source not in members:
            problems.append(f"component source {source} is not in the archive")
        elif not nested.get(source, False):
            problems.append(f"component source {source} is not an FMU (not a zip)")
    return problems


def ssp_sources(ssp: str | Path) -> list[str]:
    """The component sources (``resources/<name>.fmu``) of the archive's SystemStructure.ssd."""
    with zipfile.ZipFile(ssp) as zf:
        return _sources(zf.read(SSD_NAME))


def _typed(kind: str, text: str) -> Any:
    if kind == "Real":
        return float(text)
    if kind in ("Integer", "Enumeration"):
        return int(text)
    if kind == "Boolean":
        return text.strip().lower() in ("true", "1")
    return text


def parameter_set(ssp: str | Path) -> tuple[Any, dict[str, str]]:
    """(fmpy ``ParameterSet``, String bindings left out) from the archive's inline bindings.

    Parameter names are ``Component.variable`` (what fmpy's ``set_parameters`` expects for
    top-level components) and values are typed (float, int, bool) so that fmpy's ``set_value``
    sets them right. String bindings cannot be set by fmpy 0.3.32 and are returned instead,
    ``{"Component.variable": value}``.
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    ssd = read_ssd(str(ssp))
    pset = ParameterSet(name="bindings")
    skipped: dict[str, str] = {}
    for element in ssd.system.elements:
        for binding in element.parameterBindings:
            for values in binding.parameterValues:
                for p in values.parameters:
                    name = f"{element.name}.{p.name}"
                    if p.type in ("String", "Binary"):
                        skipped[name] = p.value
                        continue
                    param = Parameter(name=name, type=p.type)
                    param.value = _typed(p.type, p.value)
                    pset.parameters.append(param)
    return pset, skipped


@contextlib.contextmanager
def _start_values_as_initial_inputs() -> Iterator[None]:
    """While active, fmpy's ``instantiate_fmu`` leaves input connectors at the FMU's starts.

    ``simulate_ssp`` zeroes all connectors, then calls ``instantiate_fmu`` per component (which
    instantiates, applies the parameter set and initializes), then steps. The wrapper runs
    fmpy's function unchanged and afterwards sets each input connector's value to the start
    value of the FMU variable it names (``0.0`` where there is none), so the first step feeds
    start values instead of zeros. The module attribute is restored on exit.
    """
    import fmpy.ssp.simulation as simulation

    original = simulation.instantiate_fmu

    def instantiate_fmu(component: Any, *args: Any, **kwargs: Any) -> None:
        original(component, *args, **kwargs)
        for connector in component.connectors:
            if connector.kind == "input":
                variable = component.variables[connector.name]
                connector.value = _typed(variable.type, variable.start or "0")

    simulation.instantiate_fmu = instantiate_fmu
    try:
        yield
    finally:
        simulation.instantiate_fmu = original


def simulate_fmpy(
    ssp: str | Path,
    stop_time: float,
    step_size: float = 1e-3,
    *,
    initial_inputs: str = "start",
    bindings: bool = True,
    parameters: Mapping[str, float | int | bool] | None = None,
) -> np.ndarray:
    """Run the archive in ``fmpy.ssp.simulation.simulate_ssp``; return fmpy's structured array.

    ``initial_inputs``: ``"start"`` (input connectors start at the FMUs' start values, see the
    module docstring) or ``"zero"`` (fmpy as it is: every connector starts at 0.0).
    ``bindings``: pass the ``.ssd``'s bindings as a :func:`parameter_set` (String bindings are
    not applied). ``parameters``: more ``{"Component.variable": value}`` (Real, Integer or
    Boolean; applied after the bindings, before initialization). Columns: ``time`` and one per
    connector, ``Component.connector``; row ``k`` holds the values at ``time[k] + step_size``
    (fmpy's labelling).

    Prefer a fresh process (:func:`simulate_fmpy_subprocess`) when the same FMUs are
    instantiated elsewhere in the process, before or after (pythonfmu caveat, module docstring).
    """
    from fmpy.ssp.simulation import simulate_ssp

    if initial_inputs not in ("start", "zero"):
        raise ValueError(f"initial_inputs must be 'start' or 'zero', got {initial_inputs!r}")
    pset = parameter_set(ssp)[0] if bindings else None
    if parameters:
        from fmpy.ssp.ssd import Parameter, ParameterSet

        pset = pset if pset is not None else ParameterSet(name="parameters")
        for name, value in parameters.items():
            if isinstance(value, str):
                raise SspError(f"{name}: fmpy.ssp cannot set String variables")
            pset.parameters.append(Parameter(name=name, value=value))
    guard = (
        _start_values_as_initial_inputs() if initial_inputs == "start" else contextlib.nullcontext()
    )
    with guard:
        return simulate_ssp(str(ssp), stop_time=stop_time, step_size=step_size, parameter_set=pset)


def simulate_fmpy_subprocess(
    ssp: str | Path,
    stop_time: float,
    step_size: float = 1e-3,
    *,
    initial_inputs: str = "start",
    bindings: bool = True,
    parameters: Mapping[str, float | int | bool] | None = None,
    timeout: float = 600.0,
) -> np.ndarray:
    """:func:`simulate_fmpy` in a fresh Python process (this interpreter, same environment).

    Raises :class:`SspError` with the child's error output when the run fails (e.g. the
    plant's ``PlantInputError`` with ``initial_inputs="zero"``).
    """
    with tempfile.TemporaryDirectory(prefix="cdpr-fcn-fmpy-ssp-") as tmp:
        out = Path(tmp) / "result.npy"
        cmd = [
            sys.executable,
            "-m",
            "sims.cosim.ssp",
            str(Path(ssp).resolve()),
            "--stop-time",
            repr(float(stop_time)),
            "--step-size",
            repr(float(step_size)),
            "--initial-inputs",
            initial_inputs,
            "--out",
            str(out),
        ] + ([] if bindings else ["--no-bindings"])
        if parameters:
            cmd += ["--parameters", json.dumps(dict(parameters))]
        env = dict(os.environ)  # this project importable also when it is not installed
        root = str(Path(__file__).resolve().parents[2])
        paths = [root, env["PYTHONPATH"]] if env.get("PYTHONPATH") else [root]
        env["PYTHONPATH"] = os.pathsep.join(paths)
        proc = subprocess.run(
            cmd, capture_output=True, text=True, check=False, timeout=timeout, cwd=tmp, env=env
        )
        if proc.returncode != 0 or not out.is_file():
            raise SspError(
                f"fmpy.ssp run of {Path(ssp).name} failed (exit {proc.returncode}):\n"
                + (proc.stderr or proc.stdout).strip()[-4000:]
            )
        return np.load(out)


@dataclass
class Comparison:
    """fmpy.ssp vs the project's master on the same archive, outputs at the same times.

    ``time``: the communication points compared (t_1 ... t_N; t_0 is not in fmpy's result).
    ``fmpy``/``master``: ``{"Component.output": values}`` at those times. ``skipped``: String
    bindings fmpy could not apply (given to the master as the FMUs' start values instead).
    """

    time: np.ndarray
    fmpy: dict[str, np.ndarray]
    master: dict[str, np.ndarray]
    skipped: dict[str, str] = field(default_factory=dict)

    def max_abs_diff(self, prefix: str = "") -> float:
        """Largest |fmpy - master| over all compared signals whose name starts with prefix."""
        diffs = [
            float(np.max(np.abs(self.fmpy[k] - self.master[k])))
            for k in self.fmpy
            if k.startswith(prefix)
        ]
        if not diffs:
            raise KeyError(f"no compared signal starts with {prefix!r}")
        return max(diffs)

    def max_abs_diff_after(self, t: float, prefix: str = "") -> float:
        """As :meth:`max_abs_diff`, over the communication points after ``t`` only."""
        sel = self.time > t + 1e-12
        return max(
            float(np.max(np.abs(self.fmpy[k][sel] - self.master[k][sel])))
            for k in self.fmpy
            if k.startswith(prefix)
        )


def compare_with_master(
    ssp: str | Path,
    stop_time: float,
    step_size: float = 1e-3,
    *,
    initial_inputs: str = "start",
    parameters: Mapping[str, float | int | bool] | None = None,
) -> Comparison:
    """Run the archive in fmpy.ssp (fresh process) and in :func:`sims.cosim.master.simulate`.

    The master runs the archive's own SystemStructure.ssd on the FMUs extracted from it, with
    its bindings, except that String bindings fmpy cannot apply get the FMU's start value in
    both runs. ``parameters`` (Real, Integer, Boolean) are given to both masters. Every output
    connector of the system is compared; fmpy's row k is aligned with the master's row k + 1
    (module docstring, point 3).
    """
    from fmpy import read_model_description

    from sims.cosim.master import read_ssd, simulate

    ssp = Path(ssp)
    _, skipped = parameter_set(ssp)
    fm = simulate_fmpy_subprocess(
        ssp, stop_time, step_size, initial_inputs=initial_inputs, parameters=parameters
    )
    with tempfile.TemporaryDirectory(prefix="cdpr-fcn-ssp-") as tmp:
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(tmp)
        fmu_dir = Path(tmp) / "resources"
        spec = read_ssd(Path(tmp) / SSD_NAME)
        sources = {c.name: c.source for c in spec.components}
        overrides: dict[str, Any] = dict(parameters or {})
        for key in skipped:
            comp, _, var = key.partition(".")
            md = read_model_description(str(fmu_dir / sources[comp]), validate=False)
            start = next(v.start for v in md.modelVariables if v.name == var)
            overrides[key] = start if start is not None else ""
        outputs = sorted({f"{c.start[0]}.{c.start[1]}" for c in spec.connections})
        # the master copies the FMUs it runs into its own extraction folders (kept until exit)
        result = simulate(spec, fmu_dir, stop_time, step_size, parameters=overrides, record=outputs)
    n = min(len(fm), len(result.time) - 1)
    return Comparison(
        time=result.time[1 : n + 1],
        fmpy={k: np.asarray(fm[k][:n], dtype=float) for k in outputs},
        master={k: result[k][1 : n + 1] for k in outputs},
        skipped=skipped,
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m sims.cosim.ssp ARCHIVE [--pack FMU_DIR] [--stop-time T [--out result.npy]]``:
    pack (``--pack``: the closed loop CdprFcn.ssd with the FMUs of FMU_DIR), validate
    (:func:`validate_ssp`) and run the archive in fmpy.ssp. What was written and validated goes
    to stderr; without ``--out`` the last values of the run are printed as JSON on stdout."""
    parser = argparse.ArgumentParser(prog="python -m sims.cosim.ssp", description=main.__doc__)
    parser.add_argument("ssp", help="SSP archive (e.g. build/fmus/CdprFcn.ssp)")
    parser.add_argument(
        "--pack", metavar="FMU_DIR", help="first write ARCHIVE: CdprFcn.ssd with these FMUs"
    )
    parser.add_argument("--stop-time", type=float, help="run the archive in fmpy.ssp until T s")
    parser.add_argument("--step-size", type=float, default=1e-3)
    parser.add_argument("--initial-inputs", choices=("start", "zero"), default="start")
    parser.add_argument("--no-bindings", action="store_true", help="apply no .ssd bindings")
    parser.add_argument("--parameters", help='more values as JSON, {"Component.var": value}')
    parser.add_argument("--out", help=".npy file for fmpy's structured result array")
    args = parser.parse_args(argv)

    def report(message: str) -> None:
        print(f"python -m sims.cosim.ssp: {message}", file=sys.stderr)

    if args.pack:
        from sims.cosim.loops import FCN_LOOP_SSD

        fmus = sorted(Path(args.pack).glob("*.fmu"))
        try:
            report(f"wrote {write_ssp(FCN_LOOP_SSD, fmus, args.ssp)}")
        except SspError as exc:
            report(f"error: {' '.join(str(exc).split())}")
            return 2
    problems = validate_ssp(args.ssp)
    if problems:
        report(f"error: {args.ssp} is not valid ({SSP_CHECKS}): " + "; ".join(problems))
        return 2
    report(f"{args.ssp}: valid ({SSP_CHECKS}: no problem)")
    if args.stop_time is None:
        return 0
    result = simulate_fmpy(
        args.ssp,
        args.stop_time,
        args.step_size,
        initial_inputs=args.initial_inputs,
        bindings=not args.no_bindings,
        parameters=json.loads(args.parameters) if args.parameters else None,
    )
    if args.out:
        np.save(args.out, result)
        report(f"wrote {args.out} ({len(result)} rows, {len(result.dtype.names)} columns)")
    else:
        last = {n: float(result[n][-1]) for n in result.dtype.names}
        print(json.dumps(last, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
