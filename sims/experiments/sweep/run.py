"""Running a sweep on dask.distributed: worker set-up and instance pools, one task per point,
resume, ``--compare-serial``."""

from __future__ import annotations

import atexit
import contextlib
import inspect
import json
import logging
import math
import os
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sims.cosim.master import InstancePool

from .spec import (
    SETTINGS_KEYS,
    Point,
    SpecError,
    SweepSpec,
    check_overrides,
    estimated_steps,
    expand_points,
    point_function,
)
from .table import write_table

__all__ = [
    "prepare_worker",
    "run_point",
    "run_sweep",
    "worker_pool",
]


# One pool per worker process: its points reuse the instances, reset between runs. The pool runs
# one simulation at a time, which pythonfmu needs (its instances share the process' interpreter),
# so a worker with several threads runs its points one after another.
_POOL: InstancePool | None = None


_POOL_LOCK = threading.Lock()


def worker_pool() -> InstancePool:
    """This process' :class:`~sims.cosim.master.InstancePool` (created on first use, freed at
    exit)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            from sims.cosim.master import InstancePool

            _POOL = InstancePool()
            atexit.register(_POOL.close, wait=False)
        return _POOL


def _scalar(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# robot file -> (mtime_ns, size, Robot): one Robot per file version and worker process
_ROBOTS: dict[str, tuple[int, int, Any]] = {}


def _robot(robot_file: str | None) -> Any:
    """The :class:`cdpr.Robot` of ``robot_file`` (None: the IPAnema Mini's None), read once per
    process and file version."""
    if robot_file is None:
        return None
    from cdpr import Robot

    st = os.stat(robot_file)
    cached = _ROBOTS.get(robot_file)
    if cached is None or cached[:2] != (st.st_mtime_ns, st.st_size):
        cached = (st.st_mtime_ns, st.st_size, Robot.from_file(robot_file))
        _ROBOTS[robot_file] = cached
    return cached[2]


def run_point(
    experiment: str,
    parameters: Mapping[str, Any],
    fmu_dir: str,
    robot_file: str | None = None,
) -> dict[str, Any]:
    """Run one point (a Dask task): never raises, a failure is returned with its error.

    ``parameters``: the point's expanded keys; those with a dot are FMU parameter overrides,
    ``preset``/``step`` go to the settings, the rest are arguments of the experiment function.
    A trajectory at speed 0 runs :func:`~sims.experiments.scenarios.static_line` directly (as
    ``trajectory``
    would), so that its own keywords (``n_poses``, ``hold``, ...) reach it; each function gets
    only the keywords it takes (a moving point ignores ``n_poses``, the static one ``t_after``).
    Returns ``{"status": "ok"|"failed", "error", "summary", "wall_s", "worker", "instantiated"}``;
    ``instantiated``: the FMU instances the point had to create (0 when it reused the worker's,
    :func:`worker_pool`). ``robot_file``: the robot the point runs (None: the IPAnema Mini);
    the FMUs in ``fmu_dir`` are built for it, and every metric is judged by its limits and
    f_ref (:class:`~sims.experiments.scenarios.Settings`).
    """
    from sims.experiments import scenarios
    from sims.experiments.scenarios import Settings

    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    pool = worker_pool()
    created = pool.instantiated
    try:
        kwargs = {k: v for k, v in parameters.items() if "." not in k and k not in SETTINGS_KEYS}
        overrides = {k: v for k, v in parameters.items() if "." in k}
        extra = {k: SETTINGS_KEYS[k](v) for k, v in parameters.items() if k in SETTINGS_KEYS}
        if robot_file is not None:
            extra["robot"] = _robot(robot_file)
        settings = Settings(
            fmu_dir=Path(fmu_dir), parameters=overrides, progress=False, pool=pool, **extra
        )
        function = getattr(scenarios, point_function(experiment, parameters))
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
    from sims.cosim.master import extracted, read_ssd, simulate

    fmus = _fmu_files(Path(fmu_dir))
    if not fmus:
        return {"pid": os.getpid(), "error": f"no FMUs in {fmu_dir} on {socket.gethostname()}"}
    try:
        for fmu in fmus:
            extracted(fmu)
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


def _systems_of(spec: SweepSpec, points: Sequence[Point], fmu_dir: Path | None = None) -> list[str]:
    """The .ssd files the points run (to warm the workers with): on another robot than the
    Mini its FCN/IK loop (:func:`sims.experiments.scenarios.robot_system`, m-sized)."""
    from sims.cosim.loops import FCN_LOOP_SSD, MPC_LOOP_SSD

    robot = _robot(spec.robot_file)
    if robot is not None and fmu_dir is not None:
        from sims.experiments.scenarios import robot_system

        return [str(robot_system(robot, fmu_dir))]
    mpc = {p.parameters.get("controller") == "mpc" for p in points}
    ssds = {MPC_LOOP_SSD if m else FCN_LOOP_SSD for m in mpc}
    return sorted(str(s) for s in ssds)


def _robot_keys(robot: Any) -> dict[str, Any]:
    """The robot of a sweep's summary and the limits and f_ref its metrics are judged by
    (nothing for the IPAnema Mini: its summary stays as it was)."""
    if robot is None:
        return {}
    return {
        "robot": robot.name,
        "robot_file": str(robot.source),
        "m": int(robot.m),
        "f_min": float(robot.f_min),
        "f_max": float(robot.f_max),
        "f_ref": float(robot.f_ref),
    }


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
    robot = _robot(spec.robot_file)
    if robot is not None:
        from sims.experiments.scenarios import built_for

        if not built_for(robot, fmu_dir):
            raise SpecError(
                f"the FMUs in {fmu_dir} were not built for robot {robot.name!r} "
                f"({spec.robot_file}): `cdpr-fcn build --robot {spec.robot_file} --out DIR`"
            )
    check_overrides(spec, fmu_dir)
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
                    prepare_worker, str(fmu_dir), _systems_of(spec, todo, fmu_dir), workers=only
                )
                for w, r in ready.items():
                    if "warm_error" in r:  # the points then fail with their own errors, or run
                        say(f"sweep: warming worker {w} failed: {r['warm_error']}")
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
                steps = {p.id: estimated_steps(spec.experiment, p.parameters, robot) for p in todo}
                todo = sorted(todo, key=lambda p: -steps[p.id])
                futures = {
                    client.submit(
                        run_point,
                        spec.experiment,
                        p.parameters,
                        str(fmu_dir),
                        spec.robot_file,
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
                    if robot is not None:  # the Mini's records stay as they were
                        record["robot"] = {"name": robot.name, "sha256": spec.robot_sha256}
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
        from ..figures import plot_sweep

        plots = plot_sweep(spec, rows, out_dir / "plots")
    wall = time.perf_counter() - t0
    result = {
        "spec": spec.name,
        "experiment": spec.experiment,
        "quick": spec.quick,
        **_robot_keys(robot),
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
