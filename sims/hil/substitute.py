"""Put a socket component in place of a local one: what ``--plant socket://HOST:PORT`` needs.

A URL ``socket://HOST:PORT[?mode=realtime&timeout_ms=2&max_misses=5]`` (or
``?reply_timeout_ms=50`` against a lossy peer) names a CDPR-HIL peer (``cdpr-fcn hil serve``).
:func:`socket_component` builds (or reuses) the socket FMU mirroring a local FMU and returns
the parameters that point it at the peer; :func:`substitute` does the whole swap on a
:class:`sims.cosim.master.SystemSpec`::

    spec = read_ssd(ssd)
    spec, extra = substitute(spec, "Plant", "socket://127.0.0.1:5555", fmu_dir)
    result = simulate(spec, fmu_dir, stop, step, parameters={**extra, **parameters})
"""

from __future__ import annotations

import copy
import json
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from .build import build_socket_fmu, builder_fingerprint, socket_fmu_name
from .interface import describe_fmu
from .socket_fmu_slave import INTERFACE_FILE, LINK_OUTPUTS

__all__ = [
    "parse_socket_url",
    "socket_component",
    "substitute",
    "is_socket_url",
    "link_connections",
]

_OPTIONS = {"mode": str, "timeout_ms": int, "max_misses": int, "reply_timeout_ms": int}


def is_socket_url(text: str | None) -> bool:
    """True if ``text`` is a ``socket://`` URL (so a CLI option can take a path or a URL)."""
    return bool(text) and str(text).startswith("socket://")


def parse_socket_url(url: str) -> dict[str, Any]:
    """The socket FMU parameters ``host``, ``port`` and any of ``mode``, ``timeout_ms``,
    ``max_misses``, ``reply_timeout_ms`` given as query options. Raises ValueError naming what
    is wrong."""
    parts = urlsplit(url)
    if parts.scheme != "socket":
        raise ValueError(f"{url!r} is not a socket://HOST:PORT URL")
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None or not 0 < port < 65536:
        raise ValueError(f"{url!r}: need socket://HOST:PORT with a port in 1..65535")
    if parts.path not in ("", "/"):
        raise ValueError(f"{url!r}: unexpected path {parts.path!r}")
    params: dict[str, Any] = {"host": parts.hostname, "port": port}
    for key, values in parse_qs(parts.query, strict_parsing=bool(parts.query)).items():
        if key not in _OPTIONS:
            raise ValueError(f"{url!r}: unknown option {key!r} (known: {', '.join(_OPTIONS)})")
        try:
            params[key] = _OPTIONS[key](values[-1])
        except ValueError:
            raise ValueError(f"{url!r}: bad value {values[-1]!r} for {key}") from None
    if params.get("mode", "lockstep") not in ("lockstep", "realtime"):
        raise ValueError(f"{url!r}: mode must be lockstep or realtime")
    return params


def _reusable(socket_fmu: Path, like: Path) -> bool:
    """An existing socket FMU built from the same ``like`` FMU by the same socket code."""
    if not socket_fmu.is_file():
        return False
    try:
        with zipfile.ZipFile(socket_fmu) as z:
            desc = json.loads(z.read(f"resources/{INTERFACE_FILE}"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return False
    mine = describe_fmu(like)
    return (
        desc.get("source_sha256") == mine["source_sha256"]
        and desc.get("builder_sha256") == builder_fingerprint()
    )


def socket_component(
    fmu_path: str | Path, url: str, out_dir: str | Path
) -> tuple[Path, dict[str, Any]]:
    """Socket FMU mirroring ``fmu_path`` in ``out_dir`` (built unless an identical one is
    there) and the parameters to set on it: ``{"host": ..., "port": ..., [mode, ...]}``."""
    params = parse_socket_url(url)
    like = Path(fmu_path).resolve()
    out_dir = Path(out_dir)
    from fmpy import read_model_description

    model_id = read_model_description(str(like), validate=False).coSimulation.modelIdentifier
    target = out_dir / f"{socket_fmu_name(model_id)}.fmu"
    if not _reusable(target, like):
        target = build_socket_fmu(like, out_dir)
    return target, params


def substitute(
    spec: Any, component: str, url: str, fmu_dir: str | Path
) -> tuple[Any, dict[str, Any]]:
    """Swap ``component`` of the system ``spec`` (a :class:`sims.cosim.master.SystemSpec`) for a
    socket FMU talking to ``url``.

    The socket FMU is written next to the local one in ``fmu_dir`` (where the master looks FMUs
    up); returns a copy of ``spec`` whose component points to it, and the overrides
    ``{"<component>.host": ..., "<component>.port": ...}`` to pass to ``simulate(parameters=)``.
    The component's other parameters (from the .ssd) stay and are forwarded to the peer.

    The socket FMU's link outputs (``f_valid``, ``frames_lost``: docs/hil-protocol.md, section
    10) are connected to every other component's input of the same name that no connection
    drives yet (the FCN controller's ``f_valid`` input): a local FMU has no such output, so the
    system's .ssd cannot carry that connection (:func:`link_connections`).
    """
    fmu_dir = Path(fmu_dir)
    comps = {c.name: c for c in spec.components}
    if component not in comps:
        raise ValueError(f"no component {component!r} in the system (have {sorted(comps)})")
    local = fmu_dir / comps[component].source
    if not local.is_file():
        raise FileNotFoundError(f"FMU {local} of component {component} not found")
    socket_fmu, params = socket_component(local, url, fmu_dir)
    new = copy.deepcopy(spec)
    new.components = [
        replace(c, source=socket_fmu.name) if c.name == component else c for c in new.components
    ]
    new.connections = list(new.connections) + link_connections(new, component, fmu_dir)
    return new, {f"{component}.{k}": v for k, v in params.items()}


def link_connections(spec: Any, component: str, fmu_dir: str | Path) -> list[Any]:
    """The connections ``component.<name> -> other.<name>`` for each link output ``name``
    (:data:`sims.hil.socket_fmu_slave.LINK_OUTPUTS`) the component's FMU has and each other
    component whose FMU has an input of that name not driven by any connection of ``spec``."""
    from fmpy import read_model_description

    from sims.cosim.ssd import Connection

    fmu_dir = Path(fmu_dir)

    def variables(source: str, causality: str) -> set[str]:
        md = read_model_description(str(fmu_dir / source), validate=False)
        return {v.name for v in md.modelVariables if v.causality == causality}

    comps = {c.name: c for c in spec.components}
    links = variables(comps[component].source, "output") & set(LINK_OUTPUTS)
    if not links:
        return []
    driven = {c.end for c in spec.connections}
    added = []
    for other in spec.components:
        if other.name == component or not (fmu_dir / other.source).is_file():
            continue
        for name in sorted(links & variables(other.source, "input")):
            if (other.name, name) not in driven:
                added.append(Connection((component, name), (other.name, name)))
    return added
