"""``FmuSlave``: the base class of every pythonfmu slave of the project.

Why a base class at all: pythonfmu 0.7.0 leaves several things to each slave that must behave the
same in all our FMUs. The facts below were checked against pythonfmu 0.7.0's Linux binary with
fmpy 0.3.32 (see ``tests/fmu_common``):

* An exception escaping any Python callback (``do_step``, ``set_real``,
  ``exit_initialization_mode``, ...) is turned into ``fmi2Fatal`` with the log message
  ``"Fatal py exception encountered: [doStep] PyObject_CallMethod\\nValueError('...')"``
  (no traceback). ``fmi2Fatal`` means "all instances are corrupt, call nothing any more" to a
  compliant master, which is far too strong for a bad input.
* The only non-fatal failure a Python slave can produce is ``do_step`` returning ``False``, which
  pythonfmu maps to ``fmi2Discard``; fmpy raises ``FMICallException`` for it, so the master sees it.
  Setters and the initialization calls have no way to return ``fmi2Error``.
* ``self.log(msg, Fmi2Status.error)`` is forwarded to the FMI logger callback after the call
  returns, with the category ``logStatusError`` -- but only if the host instantiated with
  ``loggingOn=fmi2True`` (fmpy: ``debug_logging=True``) or called ``fmi2SetDebugLogging``; without
  it pythonfmu drops every message, errors included.
* fmpy's ``simulate_fmu`` answers ``fmi2Discard`` by asking
  ``fmi2GetBooleanStatus(fmi2Terminated)``, which pythonfmu answers with true, and then ends
  the simulation early at the last successful time WITHOUT raising; the low-level
  ``FMU2Slave.doStep`` raises ``FMICallException``.
* ``fmi2GetFMUstate`` returns whatever ``_get_fmu_state`` returns (by default only the values of the
  registered variables, read through their getters); ``fmi2SetFMUstate`` passes it back to
  ``_set_fmu_state``. Serialization uses the class' ``_fmu_state_to_bytes``/``_from_bytes``
  (JSON by default, which cannot hold numpy arrays).
* ``setup_experiment`` is called as ``setup_experiment(start_time, stop_time, tolerance)``;
  ``fmi2Reset`` constructs a fresh instance of the Python class.

So this class:

* catches every exception in the FMI callbacks, logs it (type, message, traceback) with status
  error, and puts the instance into a sticky error state: the failing ``doStep``, and every later
  one, returns ``False`` until ``fmi2Reset``, ``fmi2FreeInstance`` or a ``fmi2SetFMUstate`` to a
  state saved before the error;
* publishes why it failed in the local Integer variable ``_error_code``
  (:data:`ERROR_CODE_VARIABLE`): :data:`ERROR_CODE_OK` (0), :data:`ERROR_CODE_ERROR` (1, the
  sticky error state) or :data:`ERROR_CODE_STEP_REJECTED` (2, the last ``do_step`` raised
  :class:`StepRejected`: a smaller step may succeed; not sticky). The project's FMI shim
  (``sims/cosim/fmi2_shim``, installed by the build in front of pythonfmu's binary) reads it after a
  failing call and returns ``fmi2Error`` for code 1 -- from the failing ``fmi2DoStep``, setter or
  ``fmi2ExitInitializationMode`` itself -- and ``fmi2Discard`` for code 2. Without the shim (plain
  pythonfmu, e.g. the win64 binary) both are ``fmi2Discard`` at the next ``doStep``. Exceptions
  outside the guarded callbacks (getters, ``get_internal_state``, FMU state serialization) still
  escape to pythonfmu, which then releases the instance's Python objects: the shim reports
  ``fmi2Error`` and accepts only ``fmi2FreeInstance`` for that instance afterwards;
* calls :meth:`release` when the host frees or resets the instance: the shim writes
  :data:`RELEASE_REQUEST` (-1) into ``_error_code`` before forwarding ``fmi2FreeInstance`` and
  ``fmi2Reset``. pythonfmu drops its reference to the Python object then, but that object is in
  reference cycles (pythonfmu's variable getters are closures over it), so ``__del__`` would run
  only at the next cyclic garbage collection, and a socket or file would stay open until then;
* checks all Real inputs for NaN/inf before each step;
* registers scalar and vector variables (``x[1]``..``x[n]``, FMI2 structured names) bound to
  attributes, with units, descriptions and legal causality/variability/initial;
* captures the FULL state for ``fmi2GetFMUstate``: the registered variables plus whatever
  :meth:`get_internal_state` returns (deep-copied), and serializes it with pickle;
* offers :meth:`check_sample_time` for slaves with a fixed internal sample time.

Subclasses implement :meth:`initialize` and :meth:`step` instead of pythonfmu's
``exit_initialization_mode``/``do_step``.
"""

from __future__ import annotations

import copy
import math
import os
import pickle
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

__all__ = [
    "ERROR_CODE_ERROR",
    "ERROR_CODE_OK",
    "ERROR_CODE_STEP_REJECTED",
    "ERROR_CODE_VARIABLE",
    "RELEASE_REQUEST",
    "FmuSlave",
    "SampleTimeError",
    "StepRejected",
    "check_finite",
]

# The hidden status variable read by the FMI shim (sims/cosim/fmi2_shim/fmi2_shim.c) and its values.
ERROR_CODE_VARIABLE = "_error_code"
ERROR_CODE_OK = 0
ERROR_CODE_ERROR = 1  # sticky error state: the shim returns fmi2Error
ERROR_CODE_STEP_REJECTED = 2  # the last step was rejected: the shim returns fmi2Discard
RELEASE_REQUEST = -1  # written by the shim before fmi2FreeInstance/fmi2Reset: call release()
# "0" in the environment: no echo of errors to stderr (a host that reports the FMU's log itself,
# e.g. the `cdpr-fcn` command line, which shows one line per error)
ECHO_ERRORS_ENV = "FMU_COMMON_ECHO_ERRORS"

Scalar = float | int | bool | str


class SampleTimeError(ValueError):
    """A communication step that is not a whole multiple of the slave's fixed sample time."""


class StepRejected(Exception):
    """Raise in :meth:`FmuSlave.step` when a smaller communication step could succeed.

    The FMU then returns ``fmi2Discard`` (with the shim; ``fmi2Error`` is for everything else) and
    the instance does NOT enter the error state: the master may retry from the same time with a
    smaller step, or restore an earlier FMU state. The slave must leave its state as it was at
    the start of the step (raise before changing anything, or restore it before raising); the
    message is logged with status discard.
    """


def check_finite(name: str, value: Any) -> None:
    """Raise ValueError naming the variable if ``value`` (scalar or array) contains NaN or inf.

    NaN propagates silently through numpy; a slave should reject it where it enters, with the name
    of the offending variable, rather than produce garbage forces or poses several steps later.
    """
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))
        where = "" if arr.ndim == 0 else f" at 1-based index {[int(i) + 1 for i in bad]}"
        raise ValueError(f"{name} is not finite{where}: {arr.tolist()}")


class RealWithUnit(Real):
    """pythonfmu's Real has no ``unit`` attribute; this adds it to the XML."""

    def __init__(self, name: str, unit: str | None = None, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        """pythonfmu's XML node with ``unit`` added to the ``<Real>`` child."""
        node = super().to_xml()
        if self.unit:
            node.find("Real").set("unit", self.unit)
        return node


_TYPES: dict[type, type] = {bool: Boolean, int: Integer, float: Real, str: String}


def _python_type(value: Any) -> type:
    """The FMI-relevant Python type of a start value (bool before int: bool is an int)."""
    if isinstance(value, bool | np.bool_):
        return bool
    if isinstance(value, int | np.integer):
        return int
    if isinstance(value, float | np.floating):
        return float
    if isinstance(value, str):
        return str
    raise TypeError(f"unsupported FMI variable value {value!r} of type {type(value).__name__}")


class FmuSlave(Fmi2Slave):
    """Base class of the project's co-simulation slaves; see the module docstring for why.

    Class attributes a subclass may set:

    ``sample_time``
        fixed internal sample time in s, or None; used by :meth:`check_sample_time`.
    ``check_inputs_finite``
        reject NaN/inf in any Real input before each step (default True).
    ``echo_errors_to_stderr``
        also print errors to stderr (default True): pythonfmu forwards log messages to the FMI
        logger only when the host enabled debug logging (``loggingOn``), so an error would
        otherwise go unseen. The environment variable ``FMU_COMMON_ECHO_ERRORS=0`` turns the
        echo off for every instance (for hosts that report the logged messages themselves).
    ``initial_dependencies``
        the ``ModelStructure/InitialUnknowns`` dependencies: ``{output: (known, ...)}`` with
        variable names (a vector's base name ``"l_cmd"`` stands for all its elements
        ``l_cmd[1]``.., an element name for itself); the knowns are inputs and parameters. Every
        output must be listed; ``()`` means "from no known" (a constant at initialization).
        None (the default): no ``dependencies`` attribute, i.e. every initial unknown depends on
        every known (always correct, if conservative). A slave whose interface is only known at
        instantiation overrides :meth:`initial_output_dependencies` instead.

    Initialization Mode (between ``fmi2EnterInitializationMode`` and
    ``fmi2ExitInitializationMode``): a master may read outputs there and expects them computed
    from the parameters and inputs set so far (FMI 2.0, InitialUnknowns). Every setter called in
    that mode marks the outputs dirty (as does entering the mode); a getter that asks for an
    output while they are dirty first runs :meth:`initial_outputs` under the error guard. So the
    outputs are computed when a master asks for them, not on entering the mode: a master that
    never reads them there (the project's own, ``sims.cosim.master``) pays nothing, and a
    parameter the master sets after entering is taken into account. If the hook fails, the
    instance enters the sticky error state (logged as any other error), the Real outputs read
    NaN, never a stale or zero value, and ``_error_code`` turns 1 during that getter call, which
    is how the FMI shim can tell that the getter itself failed.
    """

    sample_time: float | None = None
    check_inputs_finite: bool = True
    echo_errors_to_stderr: bool = True
    initial_dependencies: ClassVar[Mapping[str, Sequence[str]] | None] = None

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # pythonfmu prepends the FMU's resources folder to sys.path at every instantiation: keep
        # one entry per folder, or a long-running host's sys.path grows with every instance
        sys.path[:] = list(dict.fromkeys(sys.path))
        self.start_time = 0.0
        self.stop_time: float | None = None
        self.time = 0.0  # end time of the last successful step (or the start time)
        self.error: str | None = None  # set by a failure; sticky until reset/state restore
        self.step_rejected = False  # the last do_step raised StepRejected
        self._real_inputs: list[tuple[str, Callable[[], Any]]] = []
        self._real_access: tuple[dict, dict] | None = None
        self._released = False
        self.in_initialization_mode = False  # between fmi2Enter- and fmi2ExitInitializationMode
        self._initial_dirty = True  # a setter ran since initial_outputs last computed them
        self._output_vrs: frozenset[int] | None = None
        # Registered first, so it has value reference 0; the build records it for the shim anyway.
        self._error_code_vr = len(self.vars)
        self.register_variable(
            Integer(
                ERROR_CODE_VARIABLE,
                causality=Fmi2Causality.local,
                variability=Fmi2Variability.discrete,
                initial=Fmi2Initial.calculated,
                description="FMI shim status: 0 ok, 1 error (fmi2Error), 2 step rejected "
                "(fmi2Discard, a smaller step may succeed); read-only for hosts (the shim writes "
                "-1 before freeing or resetting: release resources)",
                getter=lambda: self.error_code,
            )
        )

    # --- hooks for subclasses ---------------------------------------------------------------

    def initialize(self, start_time: float) -> None:
        """Called at the end of initialization mode: parameters and inputs are final now.

        Compute the outputs for ``start_time`` here and validate parameters (raise ValueError).
        """

    def initial_outputs(self) -> None:
        """Initialization Mode: compute the outputs from the parameters and inputs set so far.

        Called when a master reads an output in Initialization Mode after a setter ran (or for
        the first time since entering it); raise ValueError for values that cannot give outputs.
        It may be called many times (a master's fixed-point iteration): an implementation skips
        expensive work when nothing it depends on changed since its last call. The outputs must
        depend on the knowns declared in :attr:`initial_dependencies` only. Default: nothing
        (the outputs keep their start values).
        """

    def initial_output_dependencies(self) -> Mapping[str, Sequence[str]] | None:
        """The InitialUnknowns dependencies written at build time (default:
        :attr:`initial_dependencies`; see there)."""
        return self.initial_dependencies

    def step(self, current_time: float, step_size: float) -> None:
        """Advance from ``current_time`` to ``current_time + step_size``; raise on failure."""
        raise NotImplementedError

    def get_internal_state(self) -> Any:
        """State not held in registered variables (e.g. ``model.get_state()``), for FMU state.

        The registered variables are saved automatically. Return anything picklable; it is
        deep-copied, so returning live arrays is fine.
        """
        return None

    def set_internal_state(self, state: Any) -> None:
        """Restore what :meth:`get_internal_state` returned (a private deep copy of it)."""

    def release(self) -> None:
        """The host frees or resets this instance (through the FMI shim): close what Python's
        reference counting would not close in time (sockets, files, threads). Called also in the
        error state, at most once per instance; exceptions are ignored (nothing could report
        them: the instance is going away)."""

    # --- variable registration --------------------------------------------------------------

    def add_parameter(
        self,
        name: str,
        value: Scalar,
        *,
        description: str,
        unit: str | None = None,
        tunable: bool = False,
    ) -> None:
        """A scalar parameter ``self.<name>`` (causality parameter, initial exact, start=value).

        ``fixed`` parameters may be set until the end of initialization mode; ``tunable=True``
        also allows changes between steps (the slave must then cope with them in ``step``).
        """
        setattr(self, name, value)
        self._register_scalar(
            name,
            _python_type(value),
            causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.tunable if tunable else Fmi2Variability.fixed,
            initial=Fmi2Initial.exact,
            description=description,
            unit=unit,
        )

    def add_input(
        self, name: str, start: Scalar, *, description: str, unit: str | None = None
    ) -> None:
        """A scalar input ``self.<name>``: Real inputs are continuous, others discrete."""
        setattr(self, name, start)
        kind = _python_type(start)
        self._register_scalar(
            name,
            kind,
            causality=Fmi2Causality.input,
            variability=self._signal_variability(kind),
            initial=None,  # FMI 2.0: no initial attribute on inputs, a start value is required
            description=description,
            unit=unit,
        )
        if kind is float:
            self._real_inputs.append((name, lambda: getattr(self, name)))

    def add_output(
        self, name: str, start: Scalar, *, description: str, unit: str | None = None
    ) -> None:
        """A scalar output ``self.<name>`` (initial calculated: set it in :meth:`initialize`).

        The type follows ``start``: ``0.0`` gives a continuous Real, ``0`` a discrete Integer.
        """
        setattr(self, name, start)
        kind = _python_type(start)
        self._register_scalar(
            name,
            kind,
            causality=Fmi2Causality.output,
            variability=self._signal_variability(kind),
            initial=Fmi2Initial.calculated,
            description=description,
            unit=unit,
        )

    def add_vector_parameter(
        self,
        name: str,
        values: Sequence[float] | np.ndarray,
        *,
        description: str,
        unit: str | Sequence[str | None] | None = None,
        tunable: bool = False,
    ) -> None:
        """Real parameters ``name[1]``..``name[n]`` bound to the float array ``self.<name>``."""
        self._add_vector(
            name,
            values,
            causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.tunable if tunable else Fmi2Variability.fixed,
            initial=Fmi2Initial.exact,
            description=description,
            unit=unit,
        )

    def add_vector_input(
        self,
        name: str,
        start: Sequence[float] | np.ndarray,
        *,
        description: str,
        unit: str | Sequence[str | None] | None = None,
    ) -> None:
        """Continuous Real inputs ``name[1]``..``name[n]`` bound to ``self.<name>``."""
        self._add_vector(
            name,
            start,
            causality=Fmi2Causality.input,
            variability=Fmi2Variability.continuous,
            initial=None,
            description=description,
            unit=unit,
        )
        self._real_inputs.append((name, lambda: getattr(self, name)))

    def add_vector_output(
        self,
        name: str,
        start: Sequence[float] | np.ndarray,
        *,
        description: str,
        unit: str | Sequence[str | None] | None = None,
    ) -> None:
        """Continuous Real outputs ``name[1]``..``name[n]`` bound to ``self.<name>``."""
        self._add_vector(
            name,
            start,
            causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous,
            initial=Fmi2Initial.calculated,
            description=description,
            unit=unit,
        )

    @staticmethod
    def _signal_variability(kind: type) -> Fmi2Variability:
        # FMI 2.0: only Real variables may be continuous.
        return Fmi2Variability.continuous if kind is float else Fmi2Variability.discrete

    def _register_scalar(
        self,
        name: str,
        kind: type,
        *,
        causality: Fmi2Causality,
        variability: Fmi2Variability,
        initial: Fmi2Initial | None,
        description: str,
        unit: str | None,
    ) -> None:
        if "." in name or "[" in name:
            raise ValueError(f"scalar variable name {name!r} must be a plain identifier")
        convert = kind

        def getter() -> Any:
            return getattr(self, name)

        def setter(value: Any) -> None:
            setattr(self, name, convert(value))

        common = dict(
            causality=causality,
            variability=variability,
            initial=initial,
            description=description,
            getter=getter,
            setter=setter,
        )
        if kind is float:
            var = RealWithUnit(name, unit=unit, **common)
        else:
            if unit is not None:
                raise ValueError(f"{name}: only Real variables can have a unit")
            var = _TYPES[kind](name, **common)
        self.register_variable(var)

    def _add_vector(
        self,
        name: str,
        values: Sequence[float] | np.ndarray,
        *,
        causality: Fmi2Causality,
        variability: Fmi2Variability,
        initial: Fmi2Initial | None,
        description: str,
        unit: str | Sequence[str | None] | None,
    ) -> None:
        arr = np.array(values, dtype=float)
        if arr.ndim != 1 or arr.size == 0:
            raise ValueError(f"{name}: a vector variable needs a non-empty 1-d array")
        setattr(self, name, arr)
        units = [unit] * arr.size if unit is None or isinstance(unit, str) else list(unit)
        if len(units) != arr.size:
            raise ValueError(f"{name}: {len(units)} units for {arr.size} elements")
        for i in range(arr.size):
            # The attribute is looked up on every access, so a slave may rebind self.<name> to a
            # new array of the same length without breaking the FMI variables.
            def getter(i: int = i) -> float:
                return float(getattr(self, name)[i])

            def setter(value: float, i: int = i) -> None:
                getattr(self, name)[i] = value

            self.register_variable(
                RealWithUnit(
                    f"{name}[{i + 1}]",
                    unit=units[i],
                    causality=causality,
                    variability=variability,
                    initial=initial,
                    description=f"{description} ({i + 1} of {arr.size})",
                    getter=getter,
                    setter=setter,
                )
            )

    # --- helpers ------------------------------------------------------------------------------

    @property
    def error_code(self) -> int:
        """The value of ``_error_code``: error state, else rejected last step, else ok."""
        if self.error is not None:
            return ERROR_CODE_ERROR
        return ERROR_CODE_STEP_REJECTED if self.step_rejected else ERROR_CODE_OK

    def check_sample_time(self, step_size: float, rel_tol: float = 1e-9) -> int:
        """Number of internal samples in a communication step of ``step_size`` seconds.

        Slaves with a fixed sample time (a discrete controller, a fixed-step integrator) must not
        silently run a step of the wrong length: a step that is not a whole multiple of
        ``sample_time`` (within ``rel_tol`` relative to the step) raises :class:`SampleTimeError`.
        """
        ts = self.sample_time
        if ts is None or not ts > 0.0:
            raise SampleTimeError(f"{type(self).__name__} has no positive sample_time set")
        n = round(step_size / ts)
        if n < 1 or abs(step_size - n * ts) > rel_tol * max(step_size, ts):
            raise SampleTimeError(
                f"communication step size {step_size!r} s is not a whole multiple of the fixed "
                f"sample time {ts!r} s of {type(self).__name__}; use a step of n * {ts!r} s"
            )
        return int(n)

    def fail(self, what: str, exc: BaseException) -> None:
        """Enter the sticky error state and log ``exc`` with status error through the FMI logger."""
        self.error = f"{what}: {type(exc).__name__}: {exc}"
        tb = "".join(traceback.format_exception(exc)).rstrip()
        message = f"[{self.instance_name}] {what} failed: {type(exc).__name__}: {exc}\n{tb}"
        self.log(message, Fmi2Status.error)
        if self.echo_errors_to_stderr and os.environ.get(ECHO_ERRORS_ENV, "1") != "0":
            print(f"{type(self).__name__} FMU error: {message}", file=sys.stderr, flush=True)

    def _guarded(self, what: str, fn: Callable[..., Any], *args: Any) -> bool:
        """Run ``fn(*args)``; on an exception log it, set the error state and return False."""
        try:
            fn(*args)
        except Exception as exc:  # every error must reach the FMI logger
            self.fail(what, exc)
            return False
        return True

    # --- pythonfmu callbacks (do not override in subclasses) --------------------------------

    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        """Remember the start/stop time of the experiment."""
        self.start_time = float(start_time)
        self.stop_time = None if stop_time is None else float(stop_time)
        self.time = self.start_time

    def enter_initialization_mode(self) -> None:
        """Initialization Mode begins: the outputs are computed at the first read of one."""
        self.in_initialization_mode = True
        self._initial_dirty = True

    def exit_initialization_mode(self) -> None:
        """Run :meth:`initialize` under the error guard."""
        self.in_initialization_mode = False
        self._guarded("fmi2ExitInitializationMode", self._initialize)

    def _refresh_initial_outputs(self, vrs: Sequence[int], what: str) -> None:
        """In Initialization Mode: run :meth:`initial_outputs` if an output in ``vrs`` is asked
        for and a setter ran since the last run (never raises: see the class docstring)."""
        if not self._initial_dirty or self.error is not None:
            return
        outputs = self._output_vrs
        if outputs is None:
            outputs = self._output_vrs = frozenset(
                vr for vr, v in self.vars.items() if v.causality == Fmi2Causality.output
            )
        if not any(vr in outputs for vr in vrs):
            return
        self._initial_dirty = False
        if not self._guarded(f"{what} in Initialization Mode", self._initial_outputs):
            for vr in outputs:  # no output value may look valid after the failure
                var = self.vars[vr]
                if isinstance(var, Real) and var.setter is not None:
                    try:
                        var.setter(math.nan)
                    except Exception:  # an output bound to something that refuses NaN
                        pass

    def _initial_outputs(self) -> None:
        self._check_inputs()
        self.initial_outputs()

    def _initialize(self) -> None:
        self._check_inputs()
        self.initialize(self.start_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Run :meth:`step` under the error guard; False on any failure (see the module doc)."""
        self.step_rejected = False
        if self.error is not None:
            self.log(
                f"[{self.instance_name}] fmi2DoStep refused at t={current_time!r}: the instance is "
                f"in the error state since {self.error}; reset or free it",
                Fmi2Status.error,
            )
            return False
        try:
            self._step(current_time, step_size)
        except StepRejected as exc:
            self.step_rejected = True
            self.log(
                f"[{self.instance_name}] fmi2DoStep from t={current_time!r} with step size "
                f"{step_size!r} rejected (retry with a smaller step): {exc}",
                Fmi2Status.discard,
            )
            return False
        except Exception as exc:  # every error must reach the FMI logger
            self.fail("fmi2DoStep", exc)
            return False
        self.time = current_time + step_size
        return True

    def _step(self, current_time: float, step_size: float) -> None:
        if not (math.isfinite(step_size) and step_size > 0.0):
            raise ValueError(f"communication step size must be > 0, got {step_size!r}")
        self._check_inputs()
        self.step(current_time, step_size)

    def _check_inputs(self) -> None:
        if not self.check_inputs_finite:
            return
        # one sum over all Real inputs is finite exactly when every input is (or it overflowed):
        # the per-variable check, which names the culprit, runs only when it is not
        total = 0.0
        for _, get in self._real_inputs:
            value = get()
            total += value if isinstance(value, float) else float(np.sum(value))
        if not math.isfinite(total):
            for name, get in self._real_inputs:
                check_finite(f"input {name}", get())

    def _real_accessors(self) -> tuple[dict[int, Callable[[], Any]], dict[int, Callable]]:
        """{vr: getter}, {vr: setter} of the Real variables, built once (after registration)."""
        if self._real_access is None:
            reals = {vr: v for vr, v in self.vars.items() if isinstance(v, Real)}
            self._real_access = (
                {vr: v.getter for vr, v in reals.items()},
                {vr: v.setter for vr, v in reals.items() if v.setter is not None},
            )
        return self._real_access

    def get_real(self, vrs: list[int]) -> list[float]:
        """pythonfmu's getter without its per-variable type dispatch (the hot path of a master).

        An unknown or non-Real reference takes pythonfmu's own path and its error.
        """
        if self.in_initialization_mode:
            self._refresh_initial_outputs(vrs, "fmi2GetReal")
        getters = self._real_accessors()[0]
        try:
            return [float(getters[vr]()) for vr in vrs]
        except KeyError:
            return super().get_real(vrs)

    def get_integer(self, vrs: list[int]) -> list[int]:
        """pythonfmu's getter; in Initialization Mode the outputs are computed first."""
        if self.in_initialization_mode:
            self._refresh_initial_outputs(vrs, "fmi2GetInteger")
        return super().get_integer(vrs)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        """pythonfmu's getter; in Initialization Mode the outputs are computed first."""
        if self.in_initialization_mode:
            self._refresh_initial_outputs(vrs, "fmi2GetBoolean")
        return super().get_boolean(vrs)

    def get_string(self, vrs: list[int]) -> list[str]:
        """pythonfmu's getter; in Initialization Mode the outputs are computed first."""
        if self.in_initialization_mode:
            self._refresh_initial_outputs(vrs, "fmi2GetString")
        return super().get_string(vrs)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """pythonfmu's setter under the error guard (an exception here would be fatal)."""
        self._initial_dirty |= self.in_initialization_mode
        setters = self._real_accessors()[1]
        try:
            for vr, value in zip(vrs, values, strict=True):
                setters[vr](value)
        except Exception:  # redo it on the guarded path, which logs what is wrong
            self._guarded("fmi2SetReal", super().set_real, vrs, values)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        """pythonfmu's setter under the error guard (an exception here would be fatal); the
        shim's release request (:data:`RELEASE_REQUEST` into ``_error_code``) calls
        :meth:`release`, in any state."""
        if len(vrs) == 1 and values[0] == RELEASE_REQUEST and vrs[0] == self._error_code_vr:
            if not self._released:
                self._released = True
                try:
                    self.release()
                except Exception:  # the instance is being freed: nobody to tell
                    pass
            return
        self._initial_dirty |= self.in_initialization_mode
        self._guarded("fmi2SetInteger", super().set_integer, vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        """pythonfmu's setter under the error guard (an exception here would be fatal)."""
        self._initial_dirty |= self.in_initialization_mode
        self._guarded("fmi2SetBoolean", super().set_boolean, vrs, values)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        """pythonfmu's setter under the error guard (an exception here would be fatal)."""
        self._initial_dirty |= self.in_initialization_mode
        self._guarded("fmi2SetString", super().set_string, vrs, values)

    # --- model description ---------------------------------------------------------------

    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's model description plus ``ModelStructure/InitialUnknowns`` with the
        dependencies of :meth:`initial_output_dependencies` (kept by
        :func:`fmu_common.model_description.fix_model_description`)."""
        root = super().to_xml({} if model_options is None else model_options)
        deps = self.initial_output_dependencies()
        if deps is None:
            return root
        structure = root.find("ModelStructure")
        node = SubElement(structure, "InitialUnknowns")
        for vr, known in self.initial_dependency_indices(deps).items():
            text = " ".join(str(i) for i in known)
            SubElement(node, "Unknown", index=str(vr + 1), dependencies=text)
        return root

    def initial_dependency_indices(self, deps: Mapping[str, Sequence[str]]) -> dict[int, list[int]]:
        """``{output vr: [1-based indices of its knowns]}`` of a dependency table by names
        (see :attr:`initial_dependencies`); raises ValueError for an unknown name, a known that
        is not an input or parameter, or an output left out."""
        by_name: dict[str, list[int]] = {}
        for vr, var in self.vars.items():
            by_name.setdefault(var.name, []).append(vr)
            base = var.name.partition("[")[0]
            if base != var.name:
                by_name.setdefault(base, []).append(vr)

        def resolve(name: str) -> list[int]:
            if name not in by_name:
                raise ValueError(
                    f"{type(self).__name__}.initial_dependencies: no variable {name!r}"
                )
            return by_name[name]

        knowns = (Fmi2Causality.input, Fmi2Causality.parameter)
        table: dict[int, list[int]] = {}
        for output, names in deps.items():
            known: set[int] = set()
            for name in names:
                for vr in resolve(name):
                    if self.vars[vr].causality not in knowns:
                        raise ValueError(
                            f"{type(self).__name__}.initial_dependencies[{output!r}]: {name!r} "
                            "is not an input or a parameter"
                        )
                    known.add(vr)
            for vr in resolve(output):
                if self.vars[vr].causality != Fmi2Causality.output:
                    raise ValueError(
                        f"{type(self).__name__}.initial_dependencies: {output!r} is not an output"
                    )
                table[vr] = sorted(i + 1 for i in known)
        missing = [
            v.name
            for vr, v in self.vars.items()
            if v.causality == Fmi2Causality.output and vr not in table
        ]
        if missing:
            raise ValueError(
                f"{type(self).__name__}.initial_dependencies: no entry for the outputs {missing}"
            )
        return dict(sorted(table.items()))

    # --- FMU state -------------------------------------------------------------------------------

    def _get_fmu_state(self) -> dict[str, Any]:
        """Everything needed to repeat a step bit-identically (see :meth:`get_internal_state`)."""
        return {
            "variables": {vr: var.getter() for vr, var in self.vars.items()},
            "internal": copy.deepcopy(self.get_internal_state()),
            "time": self.time,
            "start_time": self.start_time,
            "stop_time": self.stop_time,
            "error": self.error,
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`_get_fmu_state`; the saved state stays reusable."""
        try:
            for vr, value in state["variables"].items():
                setter = self.vars[vr].setter
                if setter is not None:
                    setter(value)
            self.set_internal_state(copy.deepcopy(state["internal"]))
            self.time = state["time"]
            self.start_time = state["start_time"]
            self.stop_time = state["stop_time"]
            self.error = state["error"]
            self._initial_dirty = True
        except Exception as exc:
            self.fail("fmi2SetFMUstate", exc)

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        # pickle, not pythonfmu's JSON: the internal state is typically numpy arrays. Only bytes
        # produced by this FMU should be deserialized (pickle is not safe on untrusted data).
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        return pickle.loads(data)  # only our own bytes: see _fmu_state_to_bytes
