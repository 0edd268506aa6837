"""A fixed-step co-simulation master on fmpy's FMU2Slave API.

The system (components, parameters, connections) comes from an SSP System Structure Description
(``.ssd``, parsed with fmpy's SSP reader). The master instantiates every component, applies the
parameter bindings and overrides, initializes, then steps all components with the same
communication step and routes outputs to inputs.

Ordering (Jacobi, as on a PLC): at each communication point t_k every input is set from the
outputs the components had at t_k, then every component steps from t_k to t_k+1. The controller
therefore computes its command from the forces the plant measured at t_k (at the end of the
previous cycle), and the plant applies that command during the next step, [t_k+1, t_k+2): one
cycle of I/O delay, as a PLC that reads its inputs at the start of a cycle and writes its
outputs at the end. Because no component sees another's output of the same step, the order in
which components step does not matter, and the same run always gives the same numbers.

Everything is freed when the run ends, also when a step fails: the error names the component,
the time, and the messages the FMU logged. A study of many runs passes an :class:`InstancePool`
instead: the instances are then reset (``fmi2Reset``) at the end and reused by the next run.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import shutil
import tempfile
import threading
import zipfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
)

from .ssd import ComponentSpec, Connection, MasterError, SystemSpec, read_ssd

__all__ = [
    "SystemSpec",
    "ComponentSpec",
    "Connection",
    "MasterError",
    "read_ssd",
    "simulate",
    "Result",
    "write_csv",
    "fmi2_callbacks",
    "InstancePool",
    "extracted",
]


@dataclass
class Result:
    """Recorded values at every communication point: ``time`` and one column per variable."""

    names: list[str]
    data: np.ndarray  # (steps + 1, 1 + len(names)); column 0 is time

    @property
    def time(self) -> np.ndarray:
        return self.data[:, 0]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, 1 + self.names.index(name)]
        except ValueError:
            raise KeyError(f"no recorded variable {name!r}") from None

    def vector(self, component: str, variable: str) -> np.ndarray:
        """All recorded elements ``component.variable[1..]`` as a (steps + 1, n) array."""
        cols = [
            1 + i
            for i, n in enumerate(self.names)
            if n.startswith(f"{component}.{variable}[") and n.endswith("]")
        ]
        if not cols:
            raise KeyError(f"no recorded vector {component}.{variable}")
        return self.data[:, cols]


def write_csv(result: Result, path: str | Path) -> Path:
    """CSV in the FMI cross-check convention: quoted names, time first, full float precision."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = ",".join(f'"{n}"' for n in ["time", *result.names])
    np.savetxt(path, result.data, delimiter=",", header=header, comments="", fmt="%.17g")
    return path


class _Instance:
    """A live FMU instance with prepared value-reference arrays for fast batched get/set."""

    def __init__(self, name: str, md: Any, unzip_dir: str):
        self.name = name
        self.md = md
        self.variables = {v.name: v for v in md.modelVariables}
        self.slave = FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzip_dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.instantiated = False
        # the FMU file it came from (an InstancePool keeps it under (name, path))
        self.key: _FmuKey | None = None

    def variable(self, name: str) -> Any:
        try:
            return self.variables[name]
        except KeyError:
            raise MasterError(f"component {self.name} has no variable {name!r}") from None

    def set_value(self, name: str, value: Any) -> None:
        v = self.variable(name)
        if v.type == "Real":
            self.slave.setReal([v.valueReference], [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self.slave.setInteger([v.valueReference], [int(value)])
        elif v.type == "Boolean":
            self.slave.setBoolean([v.valueReference], [bool(value)])
        else:
            self.slave.setString([v.valueReference], [str(value)])


_FmuKey = tuple[str, int, int]  # resolved path, size, mtime: a rebuilt FMU is another FMU


def _fmu_key(fmu_path: Path) -> _FmuKey:
    st = fmu_path.stat()
    return (str(fmu_path.resolve()), st.st_size, st.st_mtime_ns)


class InstancePool:
    """Live FMU instances kept between runs of :func:`simulate` and reset before reuse.

    ``simulate(..., pool=pool)`` takes each component's instance from the pool (matched by
    component name and FMU file, size and mtime) or instantiates a new one, and gives it back
    when the run ends, successful or not: the pool then calls ``fmi2Reset``, which FMI 2.0
    allows in every state but after fmi2Fatal and which returns the instance to the state right
    after ``fmi2Instantiate``, so the next run sets its parameters and initializes it like a new
    one (pythonfmu builds a fresh model object in its reset: no state leaks from run to run).
    An instance whose reset fails (after fmi2Fatal) is freed and replaced by a new one when
    next asked for, and so are the idle instances of an FMU file that changed (size or mtime;
    note that pythonfmu keeps the slave's Python modules of the first load in ``sys.modules``).
    Without a pool, :func:`simulate` uses a private one that frees every instance at the end.

    The pool also keeps the parsed model descriptions and one logger: messages go to the run
    that currently uses the pool. One run at a time (pythonfmu instances share one Python
    interpreter): a second thread's run waits; a run started from inside a run on the same
    thread (e.g. from its ``log`` or an input function) gets private instances instead.
    :meth:`close` frees the idle instances (the pool is also a context manager); a pool dropped
    without it keeps them until the process ends.

    Counters: ``instantiated`` (``fmi2Instantiate`` calls), ``reused`` (instances taken from
    the pool), ``discarded`` (freed because their reset failed).
    """

    def __init__(self, keep: bool = True):
        self.keep = keep
        self.instantiated = 0
        self.reused = 0
        self.discarded = 0
        self._idle: dict[tuple[str, str], tuple[_FmuKey, list[_Instance]]] = {}
        self._descriptions: dict[_FmuKey, Any] = {}
        self._sink: Callable[[str, int, str, str], None] | None = None
        self._lock = threading.Lock()
        self._owner: int | None = None  # the thread whose run holds the lock
        self._callbacks = fmi2_callbacks(self._dispatch)

    def _dispatch(self, name: str, status: int, category: str, text: str) -> None:
        if self._sink is not None:
            self._sink(name, status, category, text)

    @contextlib.contextmanager
    def _session(self, log: Callable[[str, int, str, str], None]) -> Iterator[list[_Instance]]:
        """One run: messages go to ``log``; the instances the run appends are given back."""
        taken: list[_Instance] = []
        with self._lock:
            self._sink, self._owner = log, threading.get_ident()
            try:
                yield taken
            finally:
                for inst in taken:
                    self._give_back(inst)
                self._sink = self._owner = None

    def _busy_here(self) -> bool:
        """A run of this thread holds the pool (a nested run must not wait for itself)."""
        return self._owner == threading.get_ident()

    def _take(self, name: str, fmu_path: Path) -> _Instance:
        key = _fmu_key(fmu_path)
        slot = (name, key[0])
        held_key, idle = self._idle.get(slot, (key, []))
        if held_key != key:  # the FMU was rebuilt: its old instances are of no use
            for inst in idle:
                self._free(inst)
            idle = []
        self._idle[slot] = (key, idle)
        if idle:
            self.reused += 1
            return idle.pop()
        if key not in self._descriptions:
            self._descriptions[key] = read_model_description(str(fmu_path), validate=False)
        inst = _Instance(name, self._descriptions[key], extracted(fmu_path))
        # pythonfmu forwards log messages (errors included) only with logging on
        inst.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        inst.instantiated = True
        inst.key = key
        self.instantiated += 1
        return inst

    def _give_back(self, inst: _Instance) -> None:
        if not inst.instantiated:
            return
        if self.keep:
            try:
                inst.slave.reset()
            except Exception:  # e.g. dead after fmi2Fatal: only freeing is left
                self.discarded += 1
            else:
                held_key, idle = self._idle[(inst.name, inst.key[0])]
                if held_key == inst.key:  # else the FMU was rebuilt while this one ran
                    idle.append(inst)
                    return
        self._free(inst)

    def _free(self, inst: _Instance) -> None:
        try:
            inst.slave.freeInstance()
        except Exception:  # freeing must not hide an error being reported
            pass
        inst.instantiated = False

    def idle(self) -> int:
        """Instances waiting for a run."""
        return sum(len(idle) for _, idle in self._idle.values())

    def close(self, wait: bool = True) -> None:
        """Free every idle instance (the pool stays usable: it instantiates anew).

        wait: False gives up at once if a run holds the pool (at process exit: a point still
        running in a daemon thread must not hold up the exit; the OS reclaims its memory).
        """
        if not self._lock.acquire(blocking=wait):
            return
        try:
            for _, idle in self._idle.values():
                for inst in idle:
                    self._free(inst)
            self._idle.clear()
        finally:
            self._lock.release()

    def __enter__(self) -> InstancePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_TYPE_BUFFERS = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}


class _Block:
    """Variables of one type of one component read or written in one FMI call through
    preallocated arrays (Real, Integer or Boolean; ``values`` is a numpy view of the buffer)."""

    def __init__(self, inst: _Instance, names: list[str], kind: str):
        vrs = [inst.variable(n).valueReference for n in names]
        self.kind = kind
        self.n = len(vrs)
        self.vr = (fmi2ValueReference * self.n)(*vrs)
        self.buf = (_TYPE_BUFFERS[kind] * self.n)()
        self.values = np.ctypeslib.as_array(self.buf)
        self.component = inst.slave.component
        self.get_name, self.set_name = f"fmi2Get{kind}", f"fmi2Set{kind}"
        self.get = inst.slave._functions[self.get_name]
        self.set = inst.slave._functions[self.set_name]


def _blocks(inst: _Instance, names: list[str]) -> tuple[list[_Block], dict[str, tuple]]:
    """One :class:`_Block` per variable type of ``names`` (Real first) and, for each name, its
    (values array, index)."""
    by_kind: dict[str, list[str]] = {}
    for n in names:
        kind = inst.variable(n).type
        if kind not in _TYPE_BUFFERS:
            raise MasterError(
                f"{inst.name}.{n} is {kind}; only Real, Integer and Boolean variables are routed"
            )
        by_kind.setdefault(kind, []).append(n)
    blocks, where = [], {}
    for kind in sorted(by_kind, key=list(_TYPE_BUFFERS).index):
        blk = _Block(inst, by_kind[kind], kind)
        blocks.append(blk)
        for j, n in enumerate(by_kind[kind]):
            where[n] = (blk.values, j)
    return blocks, where


def simulate(
    system: SystemSpec | str | Path,
    fmu_dir: str | Path,
    stop_time: float,
    step_size: float = 1e-3,
    *,
    parameters: Mapping[str, Any] | None = None,
    inputs: Mapping[str, Callable[[float], float]] | None = None,
    record: list[str] | None = None,
    progress: bool | None = None,
    log: Callable[[str], None] | None = None,
    pool: InstancePool | None = None,
    record_also: list[str] | None = None,
) -> Result:
    """Run the system from t = 0 to ``stop_time`` at a fixed communication step.

    parameters: overrides ``{"Component.variable": value}`` applied after the .ssd's bindings.
    inputs: external signals ``{"Component.input": f(t)}`` set at each communication point (for
        inputs no connection drives, e.g. a payload schedule).
    record: the variables ``"Component.variable"`` to record, Real, Integer or Boolean (as
        numbers; default: every Real output of every component, i.e. every connected signal at
        its source, plus the external inputs).
    progress: show a progress bar (default: when the run has more than 5,000 steps).
    log: called with every message an FMU logs, as ``"[instance] text"``.
    pool: take the instances from this :class:`InstancePool` and give them back (reset) at the
        end, for studies of many runs; default: instantiate for this run and free at the end.
    record_also: variables recorded after those of ``record`` (or of its default), any of the
        three types, e.g. a controller's Integer and Boolean diagnostics.

    Raises :class:`MasterError` for a system that cannot run and for a component that fails:
    the message names the component, the FMI call, the time and the first line of each of the
    last messages it logged; the full messages (a Python FMU's include its traceback) are in the
    error's ``fmu_log`` attribute.
    """
    spec = system if isinstance(system, SystemSpec) else read_ssd(system)
    n_steps = _step_count(stop_time, step_size)
    _check_connections(spec)
    run = _Run(spec, Path(fmu_dir), stop_time, log)
    if pool is None or pool._busy_here():
        pool = InstancePool(keep=False)
    with pool._session(run.logger) as taken:
        run.instantiate(pool, taken)
        run.set_parameters(parameters or {})
        wiring = _Wiring(spec, run.instances, dict(inputs or {}), record, record_also)
        run.initialize(wiring)
        data = run.loop(wiring, n_steps, step_size, progress)
        run.terminate(n_steps * step_size)
        return Result(wiring.record_keys, data)


def _step_count(stop_time: float, step_size: float) -> int:
    if step_size <= 0.0 or not np.isfinite(step_size):
        raise MasterError(f"step size must be a positive number, got {step_size}")
    n_steps = int(round(stop_time / step_size))
    if n_steps < 1 or abs(n_steps * step_size - stop_time) > 1e-9 * max(1.0, stop_time):
        raise MasterError(
            f"stop time {stop_time} s must be a positive multiple of the step {step_size} s"
        )
    return n_steps


def _check_connections(spec: SystemSpec) -> None:
    names = {c.name for c in spec.components}
    for conn in spec.connections:
        for comp, _ in (conn.start, conn.end):
            if comp not in names:
                raise MasterError(f"connection {conn} refers to unknown component {comp!r}")


def _first_line(text: str) -> str:
    return next((line.strip() for line in text.splitlines() if line.strip()), "")


class _Wiring:
    """Which variables of which component are read and written, how they are routed and
    recorded.

    Per component, one :class:`_Block` per variable type and role: ``outs`` read after each
    step, ``ins`` written before it. ``routes`` copy an output value to an input value; ``ext``
    are the external input functions with their (key, component, values array, index).
    """

    def __init__(
        self,
        spec: SystemSpec,
        instances: dict[str, _Instance],
        ext: dict[str, Callable[[float], float]],
        record: list[str] | None,
        record_also: list[str] | None = None,
    ) -> None:
        out_names: dict[str, list[str]] = {c: [] for c in instances}
        in_names: dict[str, list[str]] = {c: [] for c in instances}
        routes: list[tuple[str, str, str, int]] = []
        for conn in spec.connections:
            (sc, sv), (ec, ev) = conn.start, conn.end
            if sv not in out_names[sc]:
                out_names[sc].append(sv)
            in_names[ec].append(ev)
            routes.append((sc, sv, ec, len(in_names[ec]) - 1))
        ext_slots = []
        for key in ext:
            comp, _, var = key.partition(".")
            if comp not in instances:
                raise MasterError(f"input {key!r}: no component {comp!r} in the system")
            in_names[comp].append(var)
            ext_slots.append((key, comp, len(in_names[comp]) - 1))
        record_keys = self._record_keys(instances, out_names, ext, record)
        if record_also:
            extra = [k for k in record_also if k not in record_keys]
            record_keys += self._record_keys(instances, out_names, ext, extra)
        outs: dict[str, list[_Block]] = {}
        out_at: dict[str, dict[str, tuple]] = {}
        for c, ns in out_names.items():
            if ns:
                outs[c], out_at[c] = _blocks(instances[c], ns)
        ins: dict[str, list[_Block]] = {}
        in_at: dict[str, list[tuple]] = {}
        for c, ns in in_names.items():
            if ns:
                # an input may appear twice (a connection and an external signal): one slot each
                ins[c], _ = _blocks(instances[c], list(dict.fromkeys(ns)))
                at = {}
                for blk in ins[c]:
                    for j in range(blk.n):
                        at[int(blk.vr[j])] = (blk.values, j)
                in_at[c] = [at[instances[c].variable(n).valueReference] for n in ns]
                # until their source is initialized, inputs hold their start values, not 0
                for n, (values, j) in zip(ns, in_at[c], strict=True):
                    start = instances[c].variable(n).start
                    values[j] = _start_number(start)
        ext_targets = [(key, comp, *in_at[comp][i]) for key, comp, i in ext_slots]
        rec_src = []
        for key in record_keys:
            if key in ext:
                _, _, values, idx = next(t for t in ext_targets if t[0] == key)
                rec_src.append((values, idx))
            else:
                comp, _, var = key.partition(".")
                rec_src.append(out_at[comp][var])
        self.routes = [(sc, ec) for sc, _, ec, _ in routes]
        self.outs, self.ins = outs, ins
        self.ext, self.ext_targets = ext, ext_targets
        self.route_arrays = [(*out_at[sc][sv], *in_at[ec][ei]) for sc, sv, ec, ei in routes]
        self.record_keys, self.rec_src = record_keys, rec_src

    @staticmethod
    def _record_keys(
        instances: dict[str, _Instance],
        out_names: dict[str, list[str]],
        ext: dict[str, Callable[[float], float]],
        record: list[str] | None,
    ) -> list[str]:
        """The recorded keys; adds the outputs they need to ``out_names``."""
        if record is None:
            for comp, inst in instances.items():
                for v in inst.md.modelVariables:
                    if (
                        v.causality == "output"
                        and v.type == "Real"
                        and v.name not in out_names[comp]
                    ):
                        out_names[comp].append(v.name)
            return [f"{c}.{n}" for c, ns in out_names.items() for n in ns] + list(ext)
        record_keys = list(record)
        for key in record_keys:
            comp, _, var = key.partition(".")
            if comp not in instances:
                raise MasterError(f"record {key!r}: no component {comp!r} in the system")
            if var not in out_names[comp] and key not in ext:
                out_names[comp].append(var)
        return record_keys

    def set_external(self, t: float, component: str | None = None) -> None:
        """The external inputs' values at ``t`` (of one component, or all) into the blocks."""
        for key, comp, values, idx in self.ext_targets:
            if component is None or comp == component:
                values[idx] = self.ext[key](t)


def _start_number(start: Any) -> float:
    """A start value as the number a block holds (Boolean "true"/"false" as 1/0; none: 0)."""
    if start is None:
        return 0.0
    if isinstance(start, str):
        if start in ("true", "false"):
            return 1.0 if start == "true" else 0.0
        return float(start)
    return float(start)


class _Run:
    """One run of :func:`simulate`: its instances, what they logged, and the errors to raise."""

    def __init__(
        self, spec: SystemSpec, fmu_dir: Path, stop_time: float, log: Callable[[str], None] | None
    ) -> None:
        self.spec = spec
        self.fmu_dir = fmu_dir
        self.stop_time = stop_time
        self.log = log
        self.instances: dict[str, _Instance] = {}
        self.messages: dict[str, list[str]] = {c.name: [] for c in spec.components}

    def logger(self, name: str, status: int, category: str, text: str) -> None:
        self.messages.setdefault(name, []).append(text)
        if self.log is not None:
            self.log(f"[{name}] {text}")

    def fail(self, comp: str, what: str, exc: Exception, t: float | None = None) -> MasterError:
        """The error of ``comp`` failing in ``what``; one line per logged message in the text
        (a Python FMU's message goes on with its traceback: in ``fmu_log``)."""
        at = "" if t is None else f" at t = {t:.6g} s"
        logged = "; ".join(
            line for line in map(_first_line, self.messages.get(comp, [])[-5:]) if line
        )
        # the FMU's own words, else what the FMI call reported
        detail = f": {logged}" if logged else f" ({exc})"
        error = MasterError(f"component {comp} failed in {what}{at}{detail}")
        error.fmu_log = [f"[{comp}] {m}" for m in self.messages.get(comp, [])]
        return error

    def instantiate(self, pool: InstancePool, taken: list[_Instance]) -> None:
        """Every component's instance from ``pool`` (``taken`` gets them), after setup."""
        for comp in self.spec.components:
            fmu_path = self.fmu_dir / comp.source
            if not fmu_path.is_file():
                raise MasterError(
                    f"FMU {comp.source} of component {comp.name} not found in {self.fmu_dir} "
                    "(run `cdpr-fcn build` first)"
                )
            try:
                inst = pool._take(comp.name, fmu_path)
                taken.append(inst)
                inst.slave.setupExperiment(startTime=0.0, stopTime=self.stop_time)
            except zipfile.BadZipFile:
                raise MasterError(
                    f"{fmu_path} of component {comp.name} is not an FMU (not a zip archive); "
                    "rebuild it (`cdpr-fcn build`)"
                ) from None
            except Exception as exc:
                raise self.fail(comp.name, "instantiation", exc) from None
            self.instances[comp.name] = inst

    def set_parameters(self, parameters: Mapping[str, Any]) -> None:
        """The .ssd's parameter bindings, then the overrides ``{"Component.variable": value}``."""
        overrides = {c.name: dict(c.parameters) for c in self.spec.components}
        for key, value in parameters.items():
            comp, _, var = key.partition(".")
            if comp not in overrides:
                raise MasterError(f"parameter {key!r}: no component {comp!r} in the system")
            overrides[comp][var] = value
        for comp, values in overrides.items():
            for var, value in values.items():
                try:
                    self.instances[comp].set_value(var, value)
                except MasterError:
                    raise
                except Exception as exc:
                    raise self.fail(comp, f"setting {var} = {value!r}", exc) from None

    def initialize(self, w: _Wiring) -> None:
        """Enter initialization mode everywhere, then leave it component by component.

        Each component leaves after its inputs were set from the initial outputs of those
        already initialized: the controller's first command is then the one for the
        trajectory's start pose, not for its inputs' start values (which would kick the plant
        at t = 0). A feedback loop is cut in the order of the .ssd: the component listed first
        leaves first.
        """
        instances = self.instances
        for name, inst in instances.items():
            try:
                inst.slave.enterInitializationMode()
            except Exception as exc:
                raise self.fail(name, "initialization", exc) from None
        pending, done = list(instances), set()
        while pending:
            ready = [c for c in pending if all(sc in done for sc, ec in w.routes if ec == c)]
            name = (ready or pending)[0]
            for (sc, ec), (src, si, dst, di) in zip(w.routes, w.route_arrays, strict=True):
                if ec == name and sc in done:
                    dst[di] = src[si]
            w.set_external(0.0, name)
            try:
                for blk in w.ins.get(name, ()):
                    if blk.set(blk.component, blk.vr, blk.n, blk.buf) > 1:
                        raise RuntimeError(f"{blk.set_name} failed")
                instances[name].slave.exitInitializationMode()
                for blk in w.outs.get(name, ()):
                    if blk.get(blk.component, blk.vr, blk.n, blk.buf) > 1:
                        raise RuntimeError(f"{blk.get_name} failed")
            except Exception as exc:
                raise self.fail(name, "initialization", exc) from None
            pending.remove(name)
            done.add(name)

    def loop(self, w: _Wiring, n_steps: int, step_size: float, progress: bool | None) -> np.ndarray:
        """The Jacobi steps t_0 .. t_n (module docstring); the recorded rows."""
        data = np.empty((n_steps + 1, 1 + len(w.record_keys)))
        steppers = [
            (n, inst.slave._functions["fmi2DoStep"], inst.slave.component)
            for n, inst in self.instances.items()
        ]
        show = (n_steps > 5000) if progress is None else progress
        bar = _progress(n_steps, show, self.spec.name)
        outs, ins, route_arrays, rec_src = w.outs, w.ins, w.route_arrays, w.rec_src
        fail = self.fail

        out_blocks = [(name, blk) for name, blks in outs.items() for blk in blks]
        in_blocks = [(name, blk) for name, blks in ins.items() for blk in blks]

        def read_outputs(t: float) -> None:
            for name, blk in out_blocks:
                status = blk.get(blk.component, blk.vr, blk.n, blk.buf)
                if status > 1:
                    raise fail(name, blk.get_name, RuntimeError(f"status {status}"), t)

        def record_row(k: int, t: float) -> None:
            row = data[k]
            row[0] = t
            for j, (src, idx) in enumerate(rec_src, start=1):
                row[j] = src[idx]

        read_outputs(0.0)
        for k in range(n_steps):
            t = k * step_size
            for src, si, dst, di in route_arrays:
                dst[di] = src[si]
            w.set_external(t)
            for name, blk in in_blocks:
                status = blk.set(blk.component, blk.vr, blk.n, blk.buf)
                if status > 1:
                    raise fail(name, blk.set_name, RuntimeError(f"status {status}"), t)
            record_row(k, t)
            for name, do_step, component in steppers:
                status = do_step(component, t, step_size, 1)
                if status > 1:
                    raise fail(name, "fmi2DoStep", RuntimeError(f"status {status}"), t)
            read_outputs(t + step_size)
            bar.update(1)
        t_end = n_steps * step_size
        w.set_external(t_end)
        for src, si, dst, di in route_arrays:
            dst[di] = src[si]
        record_row(n_steps, t_end)
        bar.close()
        return data

    def terminate(self, t_end: float) -> None:
        """fmi2Terminate every instance (they are freed or reset by the pool's session)."""
        for name, inst in self.instances.items():
            try:
                inst.slave.terminate()
            except Exception as exc:
                raise self.fail(name, "terminate", exc, t_end) from None


_EXTRACTED: dict[_FmuKey, str] = {}
_EXTRACT_ROOT: list[str] = []


def extracted(fmu_path: Path) -> str:
    """The FMU unzipped once per process (keyed by path, size and mtime), removed at exit.

    Saves the unzip on every run of a study. (It also sidestepped a segfault in fmi2Instantiate
    seen when an FMU was instantiated again after its first extraction had been deleted; its
    cause was pythonfmu 0.7 freeing the script's module dict, see ``fmu_common.KEEP_ALIVE``, and
    with that fixed it no longer reproduces.)
    """
    key = _fmu_key(fmu_path)
    if key not in _EXTRACTED:
        if not _EXTRACT_ROOT:
            root = tempfile.mkdtemp(prefix="cdpr-fcn-fmus-")
            _EXTRACT_ROOT.append(root)
            atexit.register(shutil.rmtree, root, True)
        target = Path(_EXTRACT_ROOT[0]) / f"{len(_EXTRACTED)}-{fmu_path.stem}"
        _EXTRACTED[key] = extract(str(fmu_path), unzipdir=str(target))
    return _EXTRACTED[key]


def fmi2_callbacks(log: Callable[[str, int, str, str], None]) -> fmi2CallbackFunctions:
    """FMI 2.0 callback functions whose logger calls ``log(instance, status, category, message)``.

    Memory comes from fmpy's calloc/free; fmpy's logger proxy formats printf-style messages of
    C FMUs. The caller must keep the returned structure alive as long as the instances live.
    """
    from fmpy import calloc, free
    from fmpy.logging import addLoggerProxy

    def logger(env, instance_name, status, category, message):  # noqa: ANN001 (C callback)
        name = instance_name.decode("utf-8", "replace") if instance_name else "?"
        cat = category.decode("utf-8", "replace") if category else ""
        log(name, int(status), cat, message.decode("utf-8", "replace") if message else "")

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))
    return callbacks


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, show: bool, desc: str) -> Any:
    if not show:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    # disable=None: no bar when stderr is not a terminal (logs, CI)
    return tqdm(total=total, desc=desc, unit="step", unit_scale=True, leave=False, disable=None)
