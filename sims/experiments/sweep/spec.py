"""Sweep specs (TOML, docs/sweeps.md): parsing, validation, ``--quick``, expansion into points with
stable ids."""

from __future__ import annotations

import hashlib
import inspect
import itertools
import json
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    pass


__all__ = [
    "DEFAULT_METRICS",
    "DISTRIBUTIONS",
    "EXPERIMENTS",
    "MAX_DEFAULT_PLOTS",
    "PlotSpec",
    "Point",
    "QUICK",
    "QUICK_SAMPLES",
    "QUICK_WHOLE_AXES",
    "RANGE",
    "SETTINGS_KEYS",
    "SHIPPED_SPECS_DIR",
    "SpecError",
    "SweepSpec",
    "check_overrides",
    "estimated_steps",
    "expand_points",
    "for_robot",
    "load_spec",
    "parse_spec",
    "point_function",
    "point_id",
    "quick_spec",
    "resolve_spec",
    "shipped_specs",
]


#: experiment name -> name of its function in sims.experiments.scenarios
EXPERIMENTS = {"disturbance": "disturbance", "trajectory": "trajectory"}


#: keys without a dot that go to :class:`sims.experiments.scenarios.Settings` instead of the
#: experiment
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


#: the shipped specs (package data): sims/experiments/sweeps/NAME.toml
SHIPPED_SPECS_DIR = Path(__file__).resolve().parents[1] / "sweeps"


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


#: ``Component.v[lo:hi]``: elements lo..hi (1-based, inclusive); ``hi`` may be a multiple of the
#: robot's cable count, ``m`` or ``3m`` (e.g. ``Plant.zero_offset[1:m]``, one per cable;
#: ``Plant.anchor_error[1:3m]``, x, y, z of each anchor)
RANGE = re.compile(r"^(?P<base>[^\[\]]+)\[(?P<lo>\d+):(?P<hi>\d+|\d*m)\]$")

#: the cable count ``m`` of a range's ``hi`` when the sweep has no robot: the IPAnema Mini's
MINI_M = 8


MAX_DEFAULT_PLOTS = 6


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
    #: the robot every point runs (:func:`for_robot`): its file (None: the IPAnema Mini), the
    #: SHA-256 of that file (part of every point id), its cable count (``m`` of index ranges)
    robot_file: str | None = None
    robot_sha256: str | None = None
    m: int = MINI_M
    #: [plot] x as written (index ranges unexpanded: ``m`` is the robot's)
    plot_keys: list[str] = field(default_factory=list)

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


def _experiment_function(name: str) -> Callable[..., tuple[dict[str, Any], Any]]:
    from sims.experiments import scenarios

    return getattr(scenarios, EXPERIMENTS[name])


def point_function(experiment: str, parameters: Mapping[str, Any]) -> str:
    """The function of sims.experiments.scenarios that runs a point: a trajectory at speed 0 is the
    static
    case, :func:`~sims.experiments.scenarios.static_line` (which is what ``trajectory`` calls for
    it)."""
    if experiment == "trajectory" and _is_zero(parameters.get("speed")):
        return "static_line"
    return EXPERIMENTS[experiment]


def _is_zero(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and value == 0


def _function_defaults(function: str) -> dict[str, Any]:
    from sims.experiments import scenarios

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


def _expand_key(key: str, cables: int = MINI_M) -> list[str]:
    """``"Plant.zero_offset[1:3]"`` -> the elements ``[1]``, ``[2]``, ``[3]``; other keys as is.

    ``cables``: the robot's m, for a range ending in ``m`` or ``km`` (``[1:3m]``: 1..3 m)."""
    m = RANGE.match(key)
    if not m:
        return [key]
    hi_text = m["hi"]
    if hi_text.endswith("m"):
        hi = int(hi_text[:-1] or 1) * cables
    else:
        hi = int(hi_text)
    lo = int(m["lo"])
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
    out = SweepSpec(experiment, mode, n, seed, fixed, grid, random, plot, name)
    out.plot_keys = list(xs)
    return out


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
    """The specs shipped with the package (``sims/experiments/sweeps/*.toml``): name -> path."""
    return {p.stem: p for p in sorted(SHIPPED_SPECS_DIR.glob("*.toml"))}


def resolve_spec(spec: str | Path) -> Path:
    """A spec's path: the file if it exists, else the shipped spec of that name
    (``workspace``, ``robustness``, or ``sims/experiments/sweeps/workspace.toml`` outside the
    repository)."""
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
    function = point_function(experiment, parameters)
    defaults = _function_defaults(function)
    out = dict(parameters)
    for key, cap in QUICK[function].items():
        value = parameters.get(key, defaults[key])
        out[key] = type(cap)(min(value, cap)) if isinstance(value, int | float) else cap
    return out


def _canonical(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def point_id(
    experiment: str, parameters: Mapping[str, Any], quick: bool = False, robot: str | None = None
) -> str:
    """A stable id of a point: 16 hex digits of SHA-256 over the experiment and its parameters.

    Independent of key order, and of the spec the point came from: the same run has the same
    id in any sweep, so a cached result serves every spec that contains it. Ints and floats are
    kept apart (``1`` and ``1.0`` are different ids; write a float as ``1.0`` throughout).
    ``quick``: a point of a ``--quick`` subset; its id is different from any full point's.
    ``robot``: the SHA-256 of the robot file the point runs (:func:`for_robot`); None for the
    IPAnema Mini, whose ids are those of a sweep without a robot.
    """
    obj: dict[str, Any] = {
        "experiment": experiment,
        "parameters": {k: _canonical(v) for k, v in parameters.items()},
    }
    if quick:
        obj["quick"] = True
    if robot is not None:
        obj["robot"] = robot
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
        for k in _expand_key(key, spec.m):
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
    fixed = {k: v for key, v in spec.fixed.items() for k in _expand_key(key, spec.m)}
    axes = list(spec.grid.items())
    combos = [
        {k: v for (key, _), v in zip(axes, values, strict=True) for k in _expand_key(key, spec.m)}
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
            pid = point_id(spec.experiment, params, quick=spec.quick, robot=spec.robot_sha256)
            if pid not in seen:
                seen.add(pid)
                points.append(Point(pid, params, sample))
    return points


def estimated_steps(experiment: str, parameters: Mapping[str, Any], robot: Any = None) -> float:
    """The communication steps a point simulates (its cost, to run the longest points first).

    ``robot``: the :class:`cdpr.Robot` of the sweep (None: the IPAnema Mini), whose home pose
    and named points the lines run between. 0 when it cannot be told (the point will fail
    anyway, or has an odd target).
    """
    try:
        function = point_function(experiment, parameters)
        args = {**_function_defaults(function), **parameters}
        step = float(parameters.get("step", 1e-3))
        if function == "disturbance":
            sim = args["t_place"] + args["t_hold"] + args["t_after"]
        elif function == "static_line":
            sim = args["n_poses"] * (args["ramp"] + args["hold"])
        else:
            from trajectory_fmu.profile import PointToPoint

            if robot is None:
                from cdpr import POSITIONS

                def pose(target: Any) -> np.ndarray:
                    xyz = POSITIONS[target] if isinstance(target, str) else target
                    return np.array([*xyz, 0.0, 0.0, 0.0], dtype=float)

                start = pose("r0")
            else:
                from sims.experiments.scenarios import pose_of, robot_home

                def pose(target: Any) -> np.ndarray:
                    return pose_of(target, robot)

                start = robot_home(robot)
            profile = PointToPoint(
                start, pose(args["target"]), args["speed"], args["a_max"], args["t_start"]
            )
            sim = profile.t_end + args["t_after"]
        return max(float(sim) / step, 0.0)
    except Exception:
        return 0.0


def check_overrides(spec: SweepSpec, fmu_dir: str | Path) -> None:
    """Every ``Component.variable`` of the spec exists in that component's FMU in ``fmu_dir`` (any
    system); raises :class:`SpecError` naming the key otherwise."""
    fmu_dir = Path(fmu_dir)
    from fmpy import read_model_description

    from sims.cosim.loops import SYSTEMS_DIR
    from sims.cosim.master import read_ssd

    variables: dict[str, set[str]] = {}
    # the shipped loops and those a build for a robot wrote beside its FMUs (m-sized)
    for ssd in [*sorted(SYSTEMS_DIR.glob("*.ssd")), *sorted(fmu_dir.glob("*.ssd"))]:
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
        for k in _expand_key(key, spec.m)
        if "." in k
    ]
    for k in keys:
        comp, _, var = k.partition(".")
        if comp not in variables:
            raise SpecError(f"{k!r}: no component {comp!r} (components: {sorted(variables)})")
        if var not in variables[comp]:
            raise SpecError(f"{k!r}: component {comp} has no parameter {var!r}")


#: keys whose values name a pose: a named point of the robot, or coordinates (m)
_POSE_KEYS = ("position", "target")


def _values(spec: SweepSpec, key: str) -> list[tuple[str, Any]]:
    """Every value ``key`` takes in the spec, with the table it is in ([random] ``choice``
    lists; other distributions draw numbers)."""
    out: list[tuple[str, Any]] = []
    if key in spec.fixed:
        out.append(("fixed", spec.fixed[key]))
    out += [("grid", v) for v in spec.grid.get(key, [])]
    dist = spec.random.get(key)
    if dist is not None and "choice" in dist:
        out += [("random", v) for v in dist["choice"]]
    return out


def for_robot(spec: SweepSpec, robot: Any) -> SweepSpec:
    """The spec run on ``robot`` (a :class:`cdpr.Robot`), checked before anything is built.

    The IPAnema Mini (``robot`` None or equal to the shipped Mini) returns ``spec`` as it is:
    the same points, ids and results as without a robot. Another robot:

    - every point id includes the SHA-256 of the robot file (a cache never mixes robots);
    - index ranges ending in ``m`` (``Plant.zero_offset[1:m]``, ``[1:3m]``) expand to its m;
    - a ``position``/``target`` must name one of its points (``home`` or its ``[points]``) or
      be coordinates x, y, z (m);
    - a plant preset made for another robot (``table2``, the Mini's fitted anchor errors) and
      the MPC controller (the Mini's comparison only) are refused, as by ``cdpr-fcn run``;
    - a disturbance without ``mass`` gets the robot's payload
      (:func:`sims.experiments.study.default_payload`: its ``[study] payload_mass``, else half
      the largest payload for which home stays wrench-feasible) in [fixed], so the table shows
      what was placed.

    Every metric of a point (p, f_dev, f_mean) is then judged by the robot's f_min, f_max and
    f_ref (:class:`sims.experiments.scenarios.Settings` with ``robot``).

    Raises
    ------
    SpecError
        One line naming the key, the value and the robot.
    """
    from sims.experiments.scenarios import (
        PRESET_ROBOTS,
        check_preset,
        is_mini,
        pose_of,
        robot_hash,
    )

    if is_mini(robot):
        return spec
    for table, value in _values(spec, "preset"):
        if value in PRESET_ROBOTS:
            try:
                check_preset(str(value), robot)
            except ValueError as exc:
                raise SpecError(f"[{table}] 'preset': {exc}") from None
    for table, value in _values(spec, "controller"):
        if value == "mpc":
            raise SpecError(
                f"[{table}] 'controller': the MPC baseline runs only on the IPAnema Mini here, "
                f"not on {robot.name!r}: use ik or fcn"
            )
    for key in _POSE_KEYS:
        for table, value in _values(spec, key):
            if not isinstance(value, str | list):
                raise SpecError(
                    f"[{table}] {key!r}: {value!r} is neither a point name nor coordinates"
                )
            try:
                pose_of(value, robot)
            except ValueError as exc:
                raise SpecError(f"[{table}] {key!r}: {exc}") from None
    for key in spec.random:
        if key in _POSE_KEYS and "choice" not in spec.random[key]:
            raise SpecError(f"[random] {key!r}: only a choice of points or coordinates")
    fixed = dict(spec.fixed)
    if spec.experiment == "disturbance" and not _values(spec, "mass"):
        from sims.experiments.study import default_payload

        # the payload `cdpr-fcn run disturbance --robot FILE` places without --mass
        try:
            fixed["mass"] = float(default_payload(robot))
        except (RuntimeError, ValueError) as exc:  # e.g. no payload limit: the user must say
            raise SpecError(
                f"disturbance on {robot.name!r}: no default payload ({exc}); set mass = KG in "
                "[fixed] or [grid]"
            ) from None
    out = replace(
        spec,
        fixed=fixed,
        robot_file=str(Path(robot.source).resolve()),
        robot_sha256=robot_hash(robot),
        m=int(robot.m),
    )
    keys = spec.plot_keys or spec.plot.x
    out.plot = replace(spec.plot, x=[k for x in keys for k in _expand_key(x, out.m)])
    # the index ranges once more, now with the robot's m (a range must still make sense)
    for table in (out.fixed, out.grid, out.random):
        for key in table:
            _expand_key(key, out.m)
    return out
