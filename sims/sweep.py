"""Parameter sweeps of the co-simulation experiments on Dask's distributed scheduler.

A sweep (a TOML spec, docs/sweeps.md) is a grid or a seeded random sample over the arguments of
an experiment of :mod:`sims.scenarios` (``disturbance`` or ``trajectory``: position/target,
speed, controller, timings, ...), the run settings (``preset``, ``step``) and any FMU parameter
override (``Plant.k_c_rel``, ``Plant.zero_offset[3]``, ``Controller.K_p``, ...). Every point is
one co-simulation, run as one task on a ``dask.distributed`` cluster: a
:class:`~distributed.LocalCluster` of worker processes by default, or an existing cluster by
address.

Workers and FMUs. Each point runs in a worker process through :func:`sims.master.simulate`,
which unzips each FMU once per process (``sims.master._extracted``) and keeps the extraction for
the process lifetime. A worker process lives for the whole sweep and keeps one
:class:`~sims.master.InstancePool` (:func:`worker_pool`): when the sweep starts,
:func:`prepare_worker` extracts the FMUs and runs the loop for one step, which instantiates its
three FMUs and loads the models' Python code; every later point takes those instances, and gives
them back reset (``fmi2Reset``) when it ends, failed or not. So a worker instantiates each
component's FMU once for its lifetime, not once per point (a point's record says how many it had
to create: ``instantiated``, 0 normally; an instance is replaced only when its reset fails or
its FMU file changed). The longest points (by simulated steps, :func:`estimated_steps`) are
started first. Workers get the FMU directory's path and never build FMUs (the command line
builds them once, before the cluster starts, if they are missing). pythonfmu FMUs run their
model in the host's Python interpreter and are not safe to run as several instances at once in
one process, so the local cluster has one thread per worker process, and the pool runs one
simulation at a time in a worker that has more threads (an existing cluster started without
``--nthreads 1``).

``--quick`` (:func:`quick_spec`): the first value of each grid axis except ``controller``, the
first two random samples, durations capped (``QUICK``); ids of their own. ``compare_serial``
(:func:`run_sweep`): the same sweep again on one worker in a fresh cache, ``speedup``.

Results. Each point has a stable id, a hash of the experiment and its parameters; its result
(status, error, the experiment's summary) is written to ``OUT/points/ID.json`` as soon as it
arrives. A rerun of the same or an extended spec skips every point whose id has a result there
(failed ones too, unless ``retry_failed``), so an interrupted sweep resumes where it stopped.
The table ``OUT/results.csv`` (one row per point of the spec) and the plots ``OUT/plots/*.png``
(a metric against a swept parameter, one series per controller) are written at the end.
"""

from __future__ import annotations

import atexit
import contextlib
import csv
import hashlib
import inspect
import itertools
import json
import logging
import math
import os
import re
import socket
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sims.master import InstancePool

__all__ = [
    "EXPERIMENTS",
    "DISTRIBUTIONS",
    "PlotSpec",
    "SweepSpec",
    "Point",
    "SpecError",
    "QUICK",
    "SHIPPED_SPECS_DIR",
    "load_spec",
    "parse_spec",
    "quick_spec",
    "shipped_specs",
    "resolve_spec",
    "check_overrides",
    "expand_points",
    "point_id",
    "run_point",
    "prepare_worker",
    "worker_pool",
    "run_sweep",
    "write_table",
    "plot_sweep",
    "cli_run",
    "cli_text",
]

#: experiment name -> name of its function in sims.scenarios
EXPERIMENTS = {"disturbance": "disturbance", "trajectory": "trajectory"}
#: keys without a dot that go to :class:`sims.scenarios.Settings` instead of the experiment
SETTINGS_KEYS = {"preset": str, "step": float}
#: distributions of ``[random]``: name -> number of arguments (None: a list of any length)
DISTRIBUTIONS: dict[str, int | None] = {
    "uniform": 2,
    "normal": 2,
    "loguniform": 2,
    "integers": 2,
    "choice": None,
}
#: metrics plotted when the spec names none
DEFAULT_METRICS = {
    "disturbance": ["p_w", "dr_mm", "f_mean_w", "alpha_settle_s"],
    "trajectory": ["f_dev_mean", "p_max", "pos_err_max_mm"],
}
#: arguments of the experiment functions a spec cannot set
_NOT_SETTABLE = {"settings", "out_dir"}
#: the shipped specs (package data): sims/sweeps/NAME.toml
SHIPPED_SPECS_DIR = Path(__file__).resolve().parent / "sweeps"
#: ``--quick``: caps on the experiments' durations (each point keeps its own value if smaller).
#: Keyed by the function that runs the point: a trajectory at speed 0 is ``static_line``.
QUICK: dict[str, dict[str, float | int]] = {
    "disturbance": {"t_place": 0.5, "t_hold": 0.5, "t_after": 0.2, "window": 0.2},
    "trajectory": {"t_start": 0.2, "t_after": 0.2},
    "static_line": {"n_poses": 3, "hold": 0.2},
}
#: ``--quick``: random samples kept (the first ones, the same draws as the full sweep's)
QUICK_SAMPLES = 2
#: ``--quick``: grid axes kept whole (all other axes keep their first value)
QUICK_WHOLE_AXES = ("controller",)
_RANGE = re.compile(r"^(?P<base>[^\[\]]+)\[(?P<lo>\d+):(?P<hi>\d+)\]$")
_MAX_DEFAULT_PLOTS = 6


class SpecError(ValueError):
    """A sweep spec is malformed; the message names the key."""


@dataclass
class PlotSpec:
    """What to plot: ``metrics`` against each of ``x``, one series per value of ``group``."""

    metrics: list[str] = field(default_factory=list)
    x: list[str] = field(default_factory=list)
    group: str | None = None


@dataclass
class SweepSpec:
    """A parsed sweep spec (see docs/sweeps.md for the TOML format)."""

    experiment: str
    mode: str = "grid"
    n: int | None = None
    seed: int | None = None
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    random: dict[str, dict[str, Any]] = field(default_factory=dict)
    plot: PlotSpec = field(default_factory=PlotSpec)
    name: str = "sweep"
    #: a ``--quick`` subset (:func:`quick_spec`): shortened runs, ids of their own
    quick: bool = False

    @property
    def swept(self) -> list[str]:
        """The parameter keys that vary across points (grid axes with > 1 value, random keys)."""
        keys = [k for k, v in self.grid.items() if len(v) > 1]
        return [*keys, *self.random]


@dataclass(frozen=True)
class Point:
    """One co-simulation of a sweep: ``parameters`` (expanded keys), its ``id`` and ``sample``.

    ``sample`` is the index of the random draw (random mode), None in grid mode.
    """

    id: str
    parameters: dict[str, Any]
    sample: int | None = None


# --- the spec ---------------------------------------------------------------------------------


def _experiment_function(name: str) -> Callable[..., tuple[dict[str, Any], Any]]:
    from sims import scenarios

    return getattr(scenarios, EXPERIMENTS[name])


def _point_function(experiment: str, parameters: Mapping[str, Any]) -> str:
    """The function of sims.scenarios that runs a point: a trajectory at speed 0 is the static
    case, :func:`~sims.scenarios.static_line` (which is what ``trajectory`` calls for it)."""
    if experiment == "trajectory" and _is_zero(parameters.get("speed")):
        return "static_line"
    return EXPERIMENTS[experiment]


def _is_zero(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and value == 0


def _function_defaults(function: str) -> dict[str, Any]:
    from sims import scenarios

    sig = inspect.signature(getattr(scenarios, function))
    return {
        p.name: p.default
        for p in sig.parameters.values()
        if p.default is not inspect.Parameter.empty and p.name not in _NOT_SETTABLE
    }


def _experiment_arguments(name: str) -> tuple[set[str], set[str]]:
    """(all settable argument names, the required ones) of an experiment function.

    A ``trajectory`` also takes the static case's keywords (``n_poses``, ``ramp``, ``hold``,
    ``window`` of ``static_line``): they apply to its speed-0 points only.
    """
    sig = inspect.signature(_experiment_function(name))
    names = {p for p in sig.parameters if p not in _NOT_SETTABLE}
    required = {
        p.name
        for p in sig.parameters.values()
        if p.name not in _NOT_SETTABLE and p.default is inspect.Parameter.empty
    }
    if name == "trajectory":
        names |= set(_function_defaults("static_line"))
    return names, required


def _expand_key(key: str) -> list[str]:
    """``"Plant.zero_offset[1:3]"`` -> the elements ``[1]``, ``[2]``, ``[3]``; other keys as is."""
    m = _RANGE.match(key)
    if not m:
        return [key]
    lo, hi = int(m["lo"]), int(m["hi"])
    if "." not in m["base"]:
        raise SpecError(f"{key!r}: an index range is only allowed for FMU parameters")
    if lo < 1 or hi < lo:
        raise SpecError(f"{key!r}: the range must be [lo:hi] with 1 <= lo <= hi (inclusive)")
    return [f"{m['base']}[{i}]" for i in range(lo, hi + 1)]


def _plain(value: Any, where: str) -> Any:
    """A TOML value usable as a parameter: bool, int, float, str, or a list of numbers."""
    if isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SpecError(f"{where}: {value} is not a finite number")
        return value
    if isinstance(value, list) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    ):
        return [float(v) for v in value]  # e.g. a target pose (x, y, z)
    raise SpecError(f"{where}: expected a number, a string, a boolean or a list of numbers")


def _check_distribution(key: str, dist: Any) -> dict[str, Any]:
    if not isinstance(dist, dict) or len(dist) != 1:
        raise SpecError(
            f"[random] {key!r}: expected one distribution, e.g. {{uniform = [-0.1, 0.1]}}; "
            f"known: {', '.join(DISTRIBUTIONS)}"
        )
    ((kind, args),) = dist.items()
    if kind not in DISTRIBUTIONS:
        raise SpecError(
            f"[random] {key!r}: unknown distribution {kind!r}; known: {', '.join(DISTRIBUTIONS)}"
        )
    if not isinstance(args, list) or not args:
        raise SpecError(f"[random] {key!r}: {kind} takes a list of arguments")
    want = DISTRIBUTIONS[kind]
    if want is not None:
        if len(args) != want or not all(
            isinstance(a, int | float) and not isinstance(a, bool) for a in args
        ):
            raise SpecError(f"[random] {key!r}: {kind} takes [{'a, b' if want == 2 else '...'}]")
        a, b = args
        if kind in ("uniform", "integers") and b < a:
            raise SpecError(f"[random] {key!r}: {kind} needs low <= high, got {args}")
        if kind == "normal" and b < 0:
            raise SpecError(f"[random] {key!r}: normal needs a standard deviation >= 0")
        if kind == "loguniform" and not 0 < a <= b:
            raise SpecError(f"[random] {key!r}: loguniform needs 0 < low <= high")
        if kind == "integers" and not (float(a).is_integer() and float(b).is_integer()):
            raise SpecError(f"[random] {key!r}: integers needs integer bounds")
    else:
        args = [_plain(a, f"[random] {key!r}") for a in args]
    return {kind: list(args)}


def parse_spec(data: Mapping[str, Any], name: str = "sweep") -> SweepSpec:
    """Check a spec's tables (as read from TOML) and build the :class:`SweepSpec`."""
    unknown = set(data) - {"sweep", "fixed", "grid", "random", "plot"}
    if unknown:
        raise SpecError(
            f"unknown table(s) {sorted(unknown)}; a spec has [sweep], [fixed], [grid], "
            "[random], [plot]"
        )
    head = dict(data.get("sweep", {}))
    experiment = head.pop("experiment", None)
    if experiment not in EXPERIMENTS:
        raise SpecError(
            f"[sweep] experiment must be one of {sorted(EXPERIMENTS)}, got {experiment!r}"
        )
    mode = head.pop("mode", "grid")
    if mode not in ("grid", "random"):
        raise SpecError(f"[sweep] mode must be 'grid' or 'random', got {mode!r}")
    n = head.pop("n", None)
    seed = head.pop("seed", None)
    name = str(head.pop("name", name))
    if head:
        raise SpecError(
            f"[sweep]: unknown key(s) {sorted(head)}; known: experiment, mode, n, seed, name"
        )
    if mode == "random":
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SpecError(f"[sweep] mode = 'random' needs n = an integer >= 1, got {n!r}")
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise SpecError(f"[sweep] mode = 'random' needs seed = an integer, got {seed!r}")
        if not data.get("random"):
            raise SpecError("mode = 'random' needs a [random] table of distributions")
    else:
        if n is not None or seed is not None:
            raise SpecError("[sweep] n and seed are for mode = 'random'")
        if data.get("random"):
            raise SpecError("a [random] table needs mode = 'random' in [sweep]")

    fixed = {str(k): _plain(v, f"[fixed] {k!r}") for k, v in dict(data.get("fixed", {})).items()}
    grid: dict[str, list[Any]] = {}
    for k, values in dict(data.get("grid", {})).items():
        if not isinstance(values, list) or not values:
            raise SpecError(f"[grid] {k!r}: expected a non-empty list of values")
        vals = [_plain(v, f"[grid] {k!r}") for v in values]
        if len({json.dumps(v) for v in vals}) != len(vals):
            raise SpecError(f"[grid] {k!r}: a value is listed twice")
        grid[str(k)] = vals
    random = {
        str(k): _check_distribution(str(k), d) for k, d in dict(data.get("random", {})).items()
    }

    # every key once (after expanding index ranges), and each a known argument or an override
    settable, required = _experiment_arguments(experiment)
    seen: dict[str, str] = {}
    for table, keys in (("fixed", fixed), ("grid", grid), ("random", random)):
        for key in keys:
            for k in _expand_key(key):
                if k in seen:
                    raise SpecError(f"{k!r} is set in both [{seen[k]}] and [{table}]")
                seen[k] = table
                if "." not in k and k not in settable and k not in SETTINGS_KEYS:
                    raise SpecError(
                        f"[{table}] {k!r} is not an argument of {experiment} "
                        f"({', '.join(sorted(settable))}), a setting ({', '.join(SETTINGS_KEYS)}) "
                        "or an FMU parameter Component.variable"
                    )
    missing = required - set(seen)
    if missing:
        raise SpecError(f"{experiment} needs {sorted(missing)} in [fixed], [grid] or [random]")

    plot_t = dict(data.get("plot", {}))
    metrics, xs, group = plot_t.pop("metrics", []), plot_t.pop("x", []), plot_t.pop("group", None)
    if plot_t:
        raise SpecError(f"[plot]: unknown key(s) {sorted(plot_t)}; known: metrics, x, group")
    for what, value in (("metrics", metrics), ("x", xs)):
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise SpecError(f"[plot] {what} must be a list of names")
    if group is not None and not isinstance(group, str):
        raise SpecError("[plot] group must be a parameter name")
    plot = PlotSpec(list(metrics), [k for x in xs for k in _expand_key(x)], group)
    return SweepSpec(experiment, mode, n, seed, fixed, grid, random, plot, name)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a TOML sweep spec; its name defaults to the file's stem."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise SpecError(f"cannot read sweep spec {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path} is not valid TOML: {exc}") from None
    return parse_spec(data, name=path.stem)


def shipped_specs() -> dict[str, Path]:
    """The specs shipped with the package (``sims/sweeps/*.toml``): name -> path."""
    return {p.stem: p for p in sorted(SHIPPED_SPECS_DIR.glob("*.toml"))}


def resolve_spec(spec: str | Path) -> Path:
    """A spec's path: the file if it exists, else the shipped spec of that name
    (``workspace``, ``robustness``, or ``sims/sweeps/workspace.toml`` outside the repository)."""
    path = Path(spec)
    if path.is_file():
        return path
    shipped = shipped_specs()
    stem = path.name.removesuffix(".toml")
    if stem in shipped and (path.parent == Path(".") or path.parent.name == "sweeps"):
        return shipped[stem]
    raise SpecError(
        f"no sweep spec {str(spec)!r} (neither a file nor a shipped spec: "
        f"{', '.join(shipped) or 'none'})"
    )


def quick_spec(spec: SweepSpec) -> SweepSpec:
    """The ``--quick`` subset of a spec, for smoke tests.

    - grid: the first value of every axis, except ``controller`` (``QUICK_WHOLE_AXES``), which
      keeps all its values so that the controllers are still compared;
    - random: the first ``QUICK_SAMPLES`` (2) samples, the same draws as the full sweep's;
    - durations capped (``QUICK``; a point's own value is kept if smaller): disturbance
      ``t_place``/``t_hold`` 0.5 s, ``t_after``/``window`` 0.2 s (1.2 s simulated instead of 9);
      a moving trajectory ``t_start``/``t_after`` 0.2 s (its motion is kept whole); the static
      case (speed 0) ``n_poses`` 3, ``hold`` 0.2 s (0.9 s simulated instead of 22.5).

    The points carry the capped values as parameters and a ``quick`` mark in their id, so their
    results never mix with the full sweep's in a cache; the name gets ``-quick``.
    """
    if spec.quick:
        return spec
    grid = {k: (v if k in QUICK_WHOLE_AXES else v[:1]) for k, v in spec.grid.items()}
    n = min(spec.n, QUICK_SAMPLES) if spec.n is not None else None
    return replace(spec, grid=grid, n=n, name=f"{spec.name}-quick", quick=True)


def _quick_parameters(experiment: str, parameters: Mapping[str, Any]) -> dict[str, Any]:
    """A point's parameters with the durations capped as ``QUICK`` says for its function."""
    function = _point_function(experiment, parameters)
    defaults = _function_defaults(function)
    out = dict(parameters)
    for key, cap in QUICK[function].items():
        value = parameters.get(key, defaults[key])
        out[key] = type(cap)(min(value, cap)) if isinstance(value, int | float) else cap
    return out


def check_overrides(spec: SweepSpec, fmu_dir: str | Path) -> None:
    """Every ``Component.variable`` of the spec exists in that component's FMU in ``fmu_dir``;
    raises :class:`SpecError` naming the key otherwise."""
    _check_overrides(spec, Path(fmu_dir))


# --- points -----------------------------------------------------------------------------------


def _canonical(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def point_id(experiment: str, parameters: Mapping[str, Any], quick: bool = False) -> str:
    """A stable id of a point: 16 hex digits of SHA-256 over the experiment and its parameters.

    Independent of key order, and of the spec the point came from: the same run has the same
    id in any sweep, so a cached result serves every spec that contains it. Ints and floats are
    kept apart (``1`` and ``1.0`` are different ids; write a float as ``1.0`` throughout).
    ``quick``: a point of a ``--quick`` subset; its id is different from any full point's.
    """
    obj: dict[str, Any] = {
        "experiment": experiment,
        "parameters": {k: _canonical(v) for k, v in parameters.items()},
    }
    if quick:
        obj["quick"] = True
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _key_seed(key: str) -> int:
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")


def _draw(dist: Mapping[str, Any], rng: np.random.Generator) -> Any:
    ((kind, args),) = dist.items()
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if kind == "normal":
        return float(rng.normal(args[0], args[1]))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
    if kind == "integers":
        return int(rng.integers(int(args[0]), int(args[1]), endpoint=True))
    return args[int(rng.integers(len(args)))]  # choice


def _draws(spec: SweepSpec, sample: int) -> dict[str, Any]:
    """Sample ``sample`` of the random keys: each key from its own stream (seed, sample, key).

    So a draw does not depend on n, on the other keys or on their order: raising n or adding a
    key keeps every existing draw (and the cached results of its points).
    """
    out: dict[str, Any] = {}
    for key, dist in spec.random.items():
        for k in _expand_key(key):
            rng = np.random.default_rng([int(spec.seed or 0), sample, _key_seed(k)])
            out[k] = _draw(dist, rng)
    return out


def expand_points(spec: SweepSpec) -> list[Point]:
    """Every point of the spec, in a stable order; identical points only once.

    grid mode: the Cartesian product of [grid] (first key slowest). random mode: n samples of
    [random], each crossed with the whole [grid] (so that, e.g., IK and FCN see the same model
    errors). [fixed] goes into every point; a quick spec's points get its capped durations.
    Keys with an index range ``v[a:b]`` set every element (the same value in [fixed]/[grid];
    an independent draw each in [random]).
    """
    fixed = {k: v for key, v in spec.fixed.items() for k in _expand_key(key)}
    axes = list(spec.grid.items())
    combos = [
        {k: v for (key, _), v in zip(axes, values, strict=True) for k in _expand_key(key)}
        for values in itertools.product(*(vals for _, vals in axes))
    ]
    samples: list[int | None] = list(range(spec.n or 0)) if spec.mode == "random" else [None]
    points: list[Point] = []
    seen: set[str] = set()
    for sample in samples:
        drawn = _draws(spec, sample) if sample is not None else {}
        for combo in combos:
            params = {**fixed, **combo, **drawn}
            if spec.quick:
                params = _quick_parameters(spec.experiment, params)
            pid = point_id(spec.experiment, params, quick=spec.quick)
            if pid not in seen:
                seen.add(pid)
                points.append(Point(pid, params, sample))
    return points


# --- one point, on a worker -------------------------------------------------------------------

# One pool per worker process: its points reuse the instances, reset between runs. The pool runs
# one simulation at a time, which pythonfmu needs (its instances share the process' interpreter),
# so a worker with several threads runs its points one after another.
_POOL: InstancePool | None = None
_POOL_LOCK = threading.Lock()


def worker_pool() -> InstancePool:
    """This process' :class:`~sims.master.InstancePool` (created on first use, freed at exit)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            from sims.master import InstancePool

            _POOL = InstancePool()
            atexit.register(_POOL.close, wait=False)
        return _POOL


def _scalar(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_point(experiment: str, parameters: Mapping[str, Any], fmu_dir: str) -> dict[str, Any]:
    """Run one point (a Dask task): never raises, a failure is returned with its error.

    ``parameters``: the point's expanded keys; those with a dot are FMU parameter overrides,
    ``preset``/``step`` go to the settings, the rest are arguments of the experiment function.
    A trajectory at speed 0 runs :func:`~sims.scenarios.static_line` directly (as ``trajectory``
    would), so that its own keywords (``n_poses``, ``hold``, ...) reach it; each function gets
    only the keywords it takes (a moving point ignores ``n_poses``, the static one ``t_after``).
    Returns ``{"status": "ok"|"failed", "error", "summary", "wall_s", "worker", "instantiated"}``;
    ``instantiated``: the FMU instances the point had to create (0 when it reused the worker's,
    :func:`worker_pool`).
    """
    from sims import scenarios
    from sims.scenarios import Settings

    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    pool = worker_pool()
    created = pool.instantiated
    try:
        kwargs = {k: v for k, v in parameters.items() if "." not in k and k not in SETTINGS_KEYS}
        overrides = {k: v for k, v in parameters.items() if "." in k}
        extra = {k: SETTINGS_KEYS[k](v) for k, v in parameters.items() if k in SETTINGS_KEYS}
        settings = Settings(
            fmu_dir=Path(fmu_dir), parameters=overrides, progress=False, pool=pool, **extra
        )
        function = getattr(scenarios, _point_function(experiment, parameters))
        if experiment == "trajectory":
            takes = inspect.signature(function).parameters
            kwargs = {k: v for k, v in kwargs.items() if k in takes}
        summary, _ = function(settings=settings, **kwargs)
        summary = {k: _scalar(v) for k, v in summary.items()}
        status, error = "ok", None
    except Exception as exc:  # a point's failure is data, the sweep goes on
        summary, status = {}, "failed"
        error = f"{type(exc).__name__}: {exc}"
    return {
        "status": status,
        "error": error,
        "summary": summary,
        "wall_s": time.perf_counter() - t0,
        "worker": worker,
        "instantiated": pool.instantiated - created,
    }


def _fmu_files(fmu_dir: Path) -> list[Path]:
    return sorted(Path(fmu_dir).glob("*.fmu"))


def prepare_worker(fmu_dir: str, warm: Sequence[str] = ()) -> dict[str, Any]:
    """Run on every worker before the points: check the FMUs and extract them (once per process).

    warm: systems (.ssd paths) to run for one step, so that the FMUs' shared libraries and the
        models' Python modules are loaded before the first point (~0.7 s, once per process)
        instead of inside it, and the instances the points will reuse are created
        (:func:`worker_pool`). A failing warm-up is reported (``warm_error``), not raised: the
        points then fail with their own errors.
    Returns ``{"pid", "fmus", "instantiated"}`` or ``{"pid", "error"}`` (e.g. the directory is
    not visible on that worker's machine). Nothing is built here.
    """
    from sims.master import _extracted, read_ssd, simulate

    fmus = _fmu_files(Path(fmu_dir))
    if not fmus:
        return {"pid": os.getpid(), "error": f"no FMUs in {fmu_dir} on {socket.gethostname()}"}
    try:
        for fmu in fmus:
            _extracted(fmu)
    except Exception as exc:
        return {"pid": os.getpid(), "error": f"{type(exc).__name__}: {exc}"}
    out: dict[str, Any] = {"pid": os.getpid(), "fmus": [f.name for f in fmus]}
    pool = worker_pool()
    created = pool.instantiated
    for ssd in warm:
        try:
            system = read_ssd(ssd)
            step = system.step_size or 1e-3
            simulate(system, fmu_dir, step, step, progress=False, pool=pool)
        except Exception as exc:
            out["warm_error"] = f"{Path(ssd).name}: {type(exc).__name__}: {exc}"
    out["instantiated"] = pool.instantiated - created
    return out


def _systems_of(spec: SweepSpec, points: Sequence[Point]) -> list[str]:
    """The .ssd files the points run (to warm the workers with)."""
    from sims.systems import FCN_LOOP_SSD, MPC_LOOP_SSD

    mpc = {p.parameters.get("controller") == "mpc" for p in points}
    ssds = {MPC_LOOP_SSD if m else FCN_LOOP_SSD for m in mpc}
    return sorted(str(s) for s in ssds)


def estimated_steps(experiment: str, parameters: Mapping[str, Any]) -> float:
    """The communication steps a point simulates (its cost, to run the longest points first).

    0 when it cannot be told (the point will fail anyway, or has an odd target).
    """
    try:
        function = _point_function(experiment, parameters)
        args = {**_function_defaults(function), **parameters}
        step = float(parameters.get("step", 1e-3))
        if function == "disturbance":
            sim = args["t_place"] + args["t_hold"] + args["t_after"]
        elif function == "static_line":
            sim = args["n_poses"] * (args["ramp"] + args["hold"])
        else:
            from cdpr import POSITIONS
            from trajectory_fmu.profile import PointToPoint

            def pose(target: Any) -> np.ndarray:
                xyz = POSITIONS[target] if isinstance(target, str) else target
                return np.array([*xyz, 0.0, 0.0, 0.0], dtype=float)

            profile = PointToPoint(
                pose("r0"), pose(args["target"]), args["speed"], args["a_max"], args["t_start"]
            )
            sim = profile.t_end + args["t_after"]
        return max(float(sim) / step, 0.0)
    except Exception:
        return 0.0


def _check_overrides(spec: SweepSpec, fmu_dir: Path) -> None:
    """Every ``Component.variable`` of the spec exists in that component's FMU (any system)."""
    from fmpy import read_model_description

    from sims.master import read_ssd
    from sims.systems import SYSTEMS_DIR

    variables: dict[str, set[str]] = {}
    for ssd in sorted(SYSTEMS_DIR.glob("*.ssd")):
        try:
            system = read_ssd(ssd)
        except Exception:  # a system being written by someone else: not ours to judge
            continue
        for comp in system.components:
            fmu = fmu_dir / comp.source
            if fmu.is_file():
                md = read_model_description(str(fmu), validate=False)
                variables.setdefault(comp.name, set()).update(v.name for v in md.modelVariables)
    keys = [
        k
        for table in (spec.fixed, spec.grid, spec.random)
        for key in table
        for k in _expand_key(key)
        if "." in k
    ]
    for k in keys:
        comp, _, var = k.partition(".")
        if comp not in variables:
            raise SpecError(f"{k!r}: no component {comp!r} (components: {sorted(variables)})")
        if var not in variables[comp]:
            raise SpecError(f"{k!r}: component {comp} has no parameter {var!r}")


# --- the sweep ----------------------------------------------------------------------------------


def _write_json(path: Path, obj: Any) -> None:
    """Atomically (write a temporary file, rename): a killed sweep leaves no half file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=_scalar) + "\n")
    os.replace(tmp, path)


def _read_cached(cache: Path, pid: str) -> dict[str, Any] | None:
    try:
        record = json.loads((cache / f"{pid}.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return record if record.get("id") == pid and record.get("status") in ("ok", "failed") else None


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler``, or of a new local cluster of processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    import dask

    # No statistical profiler in the workers: it wakes a thread every 10 ms that takes the GIL
    # from the point being simulated (there is no dashboard to show its profiles). Measured:
    # points on a lone worker 20-25 % faster without it (docs/sweeps.md).
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.WARNING,
        )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _progress(total: int, show: bool) -> Any:
    from tqdm import tqdm

    # disable=None: no bar off a terminal; stderr only (stdout is for --json)
    return tqdm(
        total=total, desc="sweep", unit="pt", disable=None if show else True, file=sys.stderr
    )


def run_sweep(
    spec: SweepSpec,
    fmu_dir: str | Path,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    retry_failed: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    compare_serial: bool = False,
) -> dict[str, Any]:
    """Run every point not yet in ``out_dir``'s cache on Dask; write the table and the plots.

    scheduler: address of an existing cluster (``tcp://host:8786``); None: a local cluster of
        ``workers`` processes with one thread each. The workers must see ``fmu_dir`` and have
        this package installed.
    retry_failed: also rerun the points whose cached result is a failure.
    compare_serial: a benchmark. Run every point (the cache is not read, its entries are
        overwritten), then the same sweep again on one worker (a local one-worker cluster, or
        one worker of ``scheduler``'s cluster) in a fresh temporary cache, and report
        ``speedup`` = its ``wall_s`` / this run's ``wall_s``.
    Returns the paths of the table and plots, the counts (``points``, ``done``: computed now
    and ok, ``failed``: computed now and failed, ``skipped``: taken from the cache,
    ``rows_ok``/``rows_failed``: in the table), ``wall_s`` (the whole run: cluster start, warm
    workers, points, table and plots), ``compute_s`` (first point submitted to last result in),
    ``busy_s`` (the points' own times summed: the work, which more workers share),
    ``instantiated`` (FMU instances the workers created for this run: 3 per worker for the FCN
    loop, as they are reused from point to point), ``speedup`` (None without
    ``compare_serial``; with it also ``serial_wall_s``, ``serial_compute_s``, ``serial_busy_s``,
    ``speedup_compute`` and ``serial_equal``: every point has the same status and summary, wall
    times aside, in both runs). ``serial_busy_s / busy_s`` above 1 means a point ran faster
    beside another than alone: a property of the machine, which then lifts ``speedup`` above
    the worker count.
    """
    say = log or (lambda msg: print(msg, file=sys.stderr))
    _import_driver_modules()
    result, records = _sweep_once(
        spec,
        fmu_dir,
        out_dir,
        scheduler=scheduler,
        workers=workers,
        retry_failed=retry_failed,
        use_cache=not compare_serial,
        one_worker=False,
        progress=progress,
        say=say,
    )
    result["speedup"] = None
    if not compare_serial:
        return result
    say(f"sweep {spec.name}: again on one worker, for the speedup")
    with tempfile.TemporaryDirectory(prefix="cdpr-fcn-sweep-serial-") as tmp:
        serial, serial_records = _sweep_once(
            spec,
            fmu_dir,
            tmp,
            scheduler=scheduler,
            workers=1,
            retry_failed=False,
            use_cache=False,
            one_worker=True,
            progress=progress,
            say=say,
        )
    result["serial_wall_s"] = serial["wall_s"]
    result["serial_compute_s"] = serial["compute_s"]
    result["serial_busy_s"] = serial["busy_s"]
    result["speedup"] = serial["wall_s"] / result["wall_s"]
    result["speedup_compute"] = (
        serial["compute_s"] / result["compute_s"] if result["compute_s"] else None
    )
    result["serial_equal"] = _same_results(records, serial_records)
    return result


def _import_driver_modules() -> None:
    """Import what a sweep's driver uses before its clock starts: in a ``compare_serial`` the
    first run would otherwise pay the imports (about 1-2 s, matplotlib most) and the second
    not, which is no property of the number of workers."""
    import dask.distributed  # noqa: F401
    import fmpy  # noqa: F401
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401
    import tqdm  # noqa: F401


def _comparable(record: Mapping[str, Any]) -> tuple[str, str]:
    summary = {k: v for k, v in record.get("summary", {}).items() if k != "wall_s"}
    return record["status"], json.dumps(summary, sort_keys=True, default=_scalar)


def _same_results(a: Mapping[str, Mapping[str, Any]], b: Mapping[str, Mapping[str, Any]]) -> bool:
    return a.keys() == b.keys() and all(_comparable(a[k]) == _comparable(b[k]) for k in a)


def _sweep_once(
    spec: SweepSpec,
    fmu_dir: str | Path,
    out_dir: str | Path,
    *,
    scheduler: str | None,
    workers: int,
    retry_failed: bool,
    use_cache: bool,
    one_worker: bool,
    progress: bool,
    say: Callable[[str], None],
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """One run of the sweep (see :func:`run_sweep`): (its result, the records by point id).

    use_cache: False reruns every point. one_worker: on a ``scheduler``'s cluster, only its
    first worker runs points.
    """
    t0 = time.perf_counter()
    fmu_dir = Path(fmu_dir).resolve()
    out_dir = Path(out_dir)
    cache = out_dir / "points"
    cache.mkdir(parents=True, exist_ok=True)
    if not _fmu_files(fmu_dir):
        raise FileNotFoundError(f"no FMUs in {fmu_dir} (run `cdpr-fcn build` first)")
    _check_overrides(spec, fmu_dir)
    points = expand_points(spec)
    records: dict[str, dict[str, Any]] = {}
    todo: list[Point] = []
    for p in points:
        cached = _read_cached(cache, p.id) if use_cache else None
        if cached is not None and (cached["status"] == "ok" or not retry_failed):
            records[p.id] = cached
        else:
            todo.append(p)
    skipped = len(records)
    done = failed = 0
    n_workers = 0
    address = None
    compute_s = None
    instantiated = 0
    say(f"sweep {spec.name}: {len(points)} points, {skipped} cached, {len(todo)} to run")
    try:
        if todo:
            from dask.distributed import as_completed

            with _client(scheduler, workers) as client:
                address = client.scheduler.address
                info = client.scheduler_info()["workers"]
                only = [sorted(info)[0]] if one_worker and scheduler and info else None
                n_workers = len(only or info)
                threads = {w["nthreads"] for a, w in info.items() if not only or a in only}
                if any(t > 1 for t in threads):
                    say(
                        "sweep: workers with several threads: pythonfmu FMUs are not "
                        "thread-safe, so each worker process runs one point at a time; start "
                        "workers with `dask worker ADDRESS --nthreads 1 --nworkers N`"
                    )
                # extract the FMUs and load the models on every worker, before any point
                ready = client.run(
                    prepare_worker, str(fmu_dir), _systems_of(spec, todo), workers=only
                )
                bad = {w: r["error"] for w, r in ready.items() if "error" in r}
                instantiated = sum(r.get("instantiated", 0) for r in ready.values())
                if bad:
                    raise FileNotFoundError(
                        f"FMUs not usable on worker(s) {bad}: the workers need the FMU "
                        f"directory {fmu_dir} (a shared file system) and this package installed"
                    )
                t_submit = time.perf_counter()
                # the longest points first (submitted first, and Dask runs higher priorities
                # first): the last points to finish are short ones, so no worker idles long at
                # the end while another finishes a long one
                steps = {p.id: estimated_steps(spec.experiment, p.parameters) for p in todo}
                todo = sorted(todo, key=lambda p: -steps[p.id])
                futures = {
                    client.submit(
                        run_point,
                        spec.experiment,
                        p.parameters,
                        str(fmu_dir),
                        key=f"sweep-{p.id}-{os.urandom(3).hex()}",
                        pure=False,
                        priority=int(steps[p.id]),
                        workers=only,
                        allow_other_workers=False,
                    ): p
                    for p in todo
                }
                bar = _progress(len(todo), progress)
                for i, fut in enumerate(as_completed(futures), start=1):
                    p = futures.pop(fut)
                    try:
                        res = fut.result()
                    except Exception as exc:  # the worker died, the task was cancelled...
                        res = {
                            "status": "failed",
                            "error": f"{type(exc).__name__}: {exc}",
                            "summary": {},
                            "wall_s": None,
                            "worker": None,
                            "instantiated": None,
                        }
                    fut.release()
                    record = {
                        "id": p.id,
                        "experiment": spec.experiment,
                        "sample": p.sample,
                        "quick": spec.quick,
                        "parameters": p.parameters,
                        **res,
                    }
                    _write_json(cache / f"{p.id}.json", record)
                    records[p.id] = record
                    instantiated += record.get("instantiated") or 0
                    if record["status"] == "ok":
                        done += 1
                    else:
                        failed += 1
                    bar.update(1)
                    if bar.disable and progress:
                        state = "ok" if record["status"] == "ok" else f"FAILED ({record['error']})"
                        say(f"sweep: {i}/{len(todo)} {p.id} {state}")
                compute_s = time.perf_counter() - t_submit
                bar.close()
    finally:
        # also when interrupted: the table and plots of what is done so far
        rows = [records[p.id] | {"sample": p.sample} for p in points if p.id in records]
        table = write_table(rows, out_dir / "results.csv", spec)
        plots = plot_sweep(spec, rows, out_dir / "plots")
    wall = time.perf_counter() - t0
    result = {
        "spec": spec.name,
        "experiment": spec.experiment,
        "quick": spec.quick,
        "table": str(table),
        "plots": [str(p) for p in plots],
        "cache": str(cache),
        "points": len(points),
        "done": done,
        "failed": failed,
        "skipped": skipped,
        "rows_ok": sum(r["status"] == "ok" for r in rows),
        "rows_failed": sum(r["status"] != "ok" for r in rows),
        "workers": n_workers,
        "scheduler": address,
        "wall_s": wall,
        "compute_s": compute_s,
        "points_per_min": (done + failed) / wall * 60.0 if done + failed else None,
        # the workers' time in points, summed: against compute_s it shows how busy they were
        "busy_s": sum(records[p.id].get("wall_s") or 0.0 for p in todo if p.id in records),
        # FMU instances the workers created for this run (warm-up and points): 3 per worker
        # for the FCN loop (4 with MPC points, which share Trajectory and Plant), however many
        # points; 0 on workers that kept theirs from an earlier sweep
        "instantiated": instantiated,
    }
    return result, records


# --- table and plots --------------------------------------------------------------------------


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return value


def _metric_names(rows: Sequence[Mapping[str, Any]], params: Sequence[str]) -> list[str]:
    names: list[str] = []
    for r in rows:
        for k, v in r.get("summary", {}).items():
            if k in params or k in names or k in ("experiment", "poses") or k in _TABLE_META:
                continue
            if isinstance(v, list | dict):
                continue
            names.append(k)
    return names


_TABLE_META = ("id", "sample", "status", "error", "worker", "point_s")


def write_table(rows: Sequence[Mapping[str, Any]], path: Path, spec: SweepSpec) -> Path:
    """One CSV row per point: id, sample, status, error, parameters, metrics, point_s, worker.

    ``error`` is the failure's message without the FMU's traceback (the point's JSON in the cache
    has it whole). Metrics are the experiment's scalar summary values (a failed point leaves
    them empty; a summary's ``wall_s`` is the simulation's, ``point_s`` the whole task's).
    """
    params: list[str] = []
    for r in rows:
        for k in r["parameters"]:
            if k not in params:
                params.append(k)
    metrics = _metric_names(rows, params)
    header = ["id", "sample", "status", "error", *params, *metrics, "point_s", "worker"]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            summary = r.get("summary", {})
            w.writerow(
                [
                    r["id"],
                    _cell(r.get("sample")),
                    r["status"],
                    _cell(_short_error(r.get("error"))),
                    *(_cell(r["parameters"].get(k)) for k in params),
                    *(_cell(summary.get(k)) for k in metrics),
                    _cell(r.get("wall_s")),
                    _cell(r.get("worker")),
                ]
            )
    os.replace(tmp, path)
    return path


def _short_error(error: str | None) -> str | None:
    """The error without the FMU's Python traceback (kept whole in the point's JSON)."""
    if error is None:
        return None
    return error.split("\nTraceback (most recent call last)")[0].strip()[:1000]


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, int | float) and math.isfinite(value):
        return float(value)
    return None


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def plot_sweep(spec: SweepSpec, rows: Sequence[Mapping[str, Any]], plot_dir: Path) -> list[Path]:
    """One PNG per swept parameter x: each metric against x, one series per group value.

    Defaults: metrics of the experiment (``DEFAULT_METRICS``), x = the swept parameters except
    the group (at most 6), group = ``controller`` when it is swept. Points of a grid are joined
    by the mean over the other axes; failed points are left out. Non-numeric x are categories.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return []
    group = spec.plot.group
    if group is None and "controller" in spec.swept:
        group = "controller"
    # default x: the swept keys but the group and the index ranges (one plot per element of a
    # vector is noise; name an element in [plot] x to get it)
    xs = spec.plot.x or [k for k in spec.swept if k != group and not _RANGE.match(k)]
    xs = xs[:_MAX_DEFAULT_PLOTS] if not spec.plot.x else xs
    wanted = spec.plot.metrics or DEFAULT_METRICS[spec.experiment]
    metrics = [m for m in wanted if any(_number(r["summary"].get(m)) is not None for r in ok)]
    if not xs or not metrics:
        return []

    def value(r: Mapping[str, Any], key: str) -> Any:
        return r["parameters"].get(key, r["summary"].get(key))

    def order(text: str) -> tuple[int, float, str]:
        v = _number(json.loads(text))
        return (0, v, "") if v is not None else (1, 0.0, text)

    groups = sorted({json.dumps(value(r, group)) for r in ok}, key=order) if group else ["null"]
    paths = []
    plot_dir.mkdir(parents=True, exist_ok=True)
    for x in xs:
        raw = [value(r, x) for r in ok]
        numeric = all(_number(v) is not None for v in raw)
        cats = [] if numeric else sorted({json.dumps(v) for v in raw}, key=order)
        fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
        for ax, metric in zip(axes[0], metrics, strict=True):
            for g in groups:
                pts = [
                    (
                        float(value(r, x)) if numeric else cats.index(json.dumps(value(r, x))),
                        _number(r["summary"].get(metric)),
                    )
                    for r in ok
                    if (not group or json.dumps(value(r, group)) == g)
                ]
                pts = [(a, b) for a, b in pts if b is not None]
                if not pts:
                    continue
                label = json.loads(g) if group else None
                px, py = np.array(pts).T
                sc = ax.scatter(px, py, s=14, alpha=0.7, label=label)
                if spec.mode == "grid" or x in spec.grid:
                    ux = np.unique(px)
                    if ux.size > 1:
                        means = [py[px == u].mean() for u in ux]
                        ax.plot(ux, means, color=sc.get_facecolor()[0], alpha=0.9)
            ax.set_xlabel(x)
            ax.set_ylabel(metric)
            if cats:
                ax.set_xticks(range(len(cats)), [str(json.loads(c)) for c in cats])
            ax.grid(alpha=0.3)
            if group:
                ax.legend(title=group, fontsize="small")
        fig.suptitle(f"{spec.name}: {spec.experiment}, {len(ok)} points")
        fig.tight_layout()
        path = plot_dir / f"{_safe(x)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# --- command line -------------------------------------------------------------------------------


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 (and ``sys.stdout``) to stderr for the block.

    For ``--json``: the FMUs' Python code and the local cluster's worker processes (which
    inherit the descriptor) then cannot write to stdout, which carries only the JSON object.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def cli_run(
    args: Any,
    prepare_fmus: Callable[[str], Path] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """``cdpr-fcn sweep``: the spec ``args.spec`` (a file, or a shipped spec's name),
    ``--scheduler``, ``--workers``, ``--out``, ``--fmu-dir`` (built once by ``prepare_fmus`` if
    missing), ``--retry-failed``, ``--quick``, ``--compare-serial``, ``--json``.
    """
    for name in ("distributed", "distributed.scheduler", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.WARNING)
    spec = load_spec(resolve_spec(args.spec))
    if getattr(args, "quick", False):
        spec = quick_spec(spec)
    if args.workers is not None and args.workers < 1:
        raise ValueError("--workers must be >= 1")
    workers = args.workers or 2
    out = Path(args.out) if args.out else Path("out/sweeps") / spec.name
    redirect = stdout_to_stderr() if args.json else contextlib.nullcontext()
    with redirect:
        fmu_dir = prepare_fmus(args.fmu_dir) if prepare_fmus else Path(args.fmu_dir)
        if args.scheduler and args.workers:
            (log or (lambda m: print(m, file=sys.stderr)))(
                "sweep: --workers is ignored with --scheduler"
            )
        return run_sweep(
            spec,
            fmu_dir,
            out,
            scheduler=args.scheduler,
            workers=workers,
            retry_failed=args.retry_failed,
            log=log,
            compare_serial=getattr(args, "compare_serial", False),
        )


def cli_text(r: Mapping[str, Any]) -> str:
    """The human-readable summary of a sweep."""
    rate = "" if r["points_per_min"] is None else f", {r['points_per_min']:.1f} points/min"
    lines = [
        f"sweep {r['spec']} ({r['experiment']}): {r['points']} points: {r['done']} done, "
        f"{r['failed']} failed, {r['skipped']} from the cache; {r['wall_s']:.1f} s on "
        f"{r['workers']} worker(s){rate}",
        f"table: {r['table']} ({r['rows_ok']} ok, {r['rows_failed']} failed)",
        f"FMU instances created by the workers: {r['instantiated']} (reused, reset, across points)",
    ]
    lines += [f"plot: {p}" for p in r["plots"]]
    if r.get("speedup") is not None:
        same = "the same results" if r["serial_equal"] else "DIFFERENT results"
        lines.append(
            f"speedup {r['speedup']:.2f} on {r['workers']} workers: one worker took "
            f"{r['serial_wall_s']:.1f} s ({same}); points alone {r['speedup_compute']:.2f}"
        )
    return "\n".join(lines)
