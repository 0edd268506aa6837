"""Round trip of one lockstep HIL step on loopback (for ``cdpr-fcn bench``: ``hil_rtt_us``).

:func:`hil_rtt` builds the socket FMU mirroring an FMU and times its ``fmi2DoStep`` with fmpy
(STEP out, REPLY back) against two peers on 127.0.0.1, each in a subprocess: an echo peer with
the FMU's interface that answers at once (the cost of the protocol and the socket FMU), and
``cdpr-fcn hil serve`` hosting the FMU (remote model included). It also times the FMU's own
set/step/get in this process. ``python -m sims.hil.bench FILE.fmu [STEPS]`` prints the JSON.
"""

from __future__ import annotations

import json
import select
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["hil_rtt", "echo_peer"]


def _open(path: Path, unzip_root: Path, name: str) -> Any:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path), validate=False)
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path), unzipdir=str(unzip_root / name)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    slave.instantiate(loggingOn=False)
    return md, slave


def _time_steps(
    slave: Any, steps: int, step_size: float, md: Any = None, iface: Any = None
) -> np.ndarray:
    """Time ``fmi2DoStep``; with ``md``/``iface`` also the batched ``fmi2SetReal`` of the Real
    inputs before and ``fmi2GetReal`` of the Real outputs after it (what the peer does)."""
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    do_step = slave._functions["fmi2DoStep"]
    component = slave.component
    blocks = []
    if md is not None:
        by_name = {v.name: v for v in md.modelVariables}
        for variables, fn in ((iface.inputs, "fmi2SetReal"), (iface.outputs, "fmi2GetReal")):
            vrs = [by_name[v.name].valueReference for v in variables if v.type == "Real"]
            vr = (fmi2ValueReference * len(vrs))(*vrs)
            buf = (fmi2Real * len(vrs))()
            if fn == "fmi2SetReal":
                slave._functions["fmi2GetReal"](component, vr, len(vrs), buf)  # start values
            blocks.append((slave._functions[fn], vr, len(vrs), buf))
    times = np.empty(steps)
    t = 0.0
    for k in range(steps):
        t0 = time.perf_counter_ns()
        if blocks:
            blocks[0][0](component, *blocks[0][1:])
        status = do_step(component, t, step_size, 1)
        if blocks:
            blocks[1][0](component, *blocks[1][1:])
        times[k] = time.perf_counter_ns() - t0
        if status > 1:
            raise RuntimeError(f"fmi2DoStep failed with status {status} at t = {t}")
        t += step_size
    return times / 1e3


def _peer(cmd: list[str]) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 60.0)
    if not ready:
        proc.kill()
        proc.wait()
        raise RuntimeError(f"peer {cmd[2:]} did not start within 60 s")
    return proc, int(json.loads(proc.stdout.readline())["port"])


def _socket_steps(
    socket_fmu: Path, root: Path, cmd: list[str], steps: int, step_size: float, name: str
) -> np.ndarray:
    proc, port = _peer(cmd)
    try:
        md, sock = _open(socket_fmu, root, name)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        sock.setupExperiment(startTime=0.0)
        sock.setInteger([vr["port"]], [port])
        sock.enterInitializationMode()
        sock.exitInitializationMode()
        times = _time_steps(sock, steps, step_size)
        sock.terminate()
        sock.freeInstance()
        return times
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def hil_rtt(
    fmu: str | Path, steps: int = 2000, step_size: float = 1e-3, warmup: int = 100
) -> dict[str, float]:
    """Round trips (us, median and 99th percentile) of one lockstep step on loopback.

    ``hil_rtt_us``/``hil_rtt_p99_us``: the socket FMU's ``fmi2DoStep`` against an echo peer
    with ``fmu``'s interface that answers at once (the protocol's and the socket FMU's cost:
    what a 1 ms hardware loop must leave room for). ``hil_rtt_served_us``/``_p99_us``: the same
    against ``cdpr-fcn hil serve`` hosting ``fmu`` (remote model included).
    ``hil_local_step_us``: in process, the batched ``fmi2SetReal`` of the inputs, ``fmi2DoStep``
    and ``fmi2GetReal`` of the outputs (the peer's work per step). Inputs keep their start values.
    """
    from .build import build_socket_fmu
    from .interface import fmu_interface

    fmu = Path(fmu).resolve()
    n = warmup + steps
    with tempfile.TemporaryDirectory(prefix="cdpr-fcn-hil-bench-") as tmp:
        root = Path(tmp)
        socket_fmu = build_socket_fmu(fmu, root / "fmus")
        echo_cmd = [sys.executable, "-m", "sims.hil.bench", "--echo-peer", str(fmu)]
        echo = _socket_steps(socket_fmu, root, echo_cmd, n, step_size, "echo")[warmup:]
        serve_cmd = [sys.executable, "-m", "sims.cli", "hil", "serve", "--fmu", str(fmu)]
        serve_cmd += ["--port", "0", "--json"]
        served = _socket_steps(socket_fmu, root, serve_cmd, n, step_size, "served")[warmup:]
        local_md, local_slave = _open(fmu, root, "local")
        local_slave.setupExperiment(startTime=0.0)
        local_slave.enterInitializationMode()
        local_slave.exitInitializationMode()
        iface = fmu_interface(fmu)
        local = _time_steps(local_slave, n, step_size, local_md, iface)[warmup:]
        local_slave.terminate()
        local_slave.freeInstance()

    def us(x: float) -> float:
        return round(float(x), 1)

    return {
        "hil_rtt_us": us(np.median(echo)),
        "hil_rtt_p99_us": us(np.percentile(echo, 99)),
        "hil_rtt_served_us": us(np.median(served)),
        "hil_rtt_served_p99_us": us(np.percentile(served, 99)),
        "hil_local_step_us": us(np.median(local)),
    }


def echo_peer(fmu: str | Path) -> None:
    """Serve one connection with ``fmu``'s interface, answering every STEP at once with the
    outputs' start values (no model); print ``{"port": ...}`` when listening."""
    import socket

    from . import protocol as P
    from .interface import describe_fmu

    desc = describe_fmu(fmu)
    iface = P.Interface.from_text(desc["interface_text"])
    starts = {v["name"]: v["start"] for v in desc["variables"]}
    outputs = [float(starts.get(v.name) or 0.0) for v in iface.outputs]
    inputs = [float(starts.get(v.name) or 0.0) for v in iface.inputs]
    codec = P.StepCodec(iface.n_inputs, iface.n_outputs)
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        print(json.dumps({"port": listener.getsockname()[1]}), flush=True)
        conn, _ = listener.accept()
    with conn:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        reader = P.FrameReader(
            conn, {P.HELLO: P.MAX_HELLO_PAYLOAD, P.STEP: codec.step_payload, P.BYE: 0}
        )
        reader.read(30.0)
        welcome = P.encode_welcome(iface.hash, inputs, outputs)
        conn.sendall(P.encode_frame(P.WELCOME, 0, welcome))
        while True:
            frame = reader.read(30.0)
            if frame is None or frame.type == P.BYE:
                if frame is not None:
                    conn.sendall(P.encode_frame(P.BYE, frame.seq))
                return
            t = struct.unpack_from("<d", frame.payload, 0)[0]
            conn.sendall(codec.reply_frame(frame.seq, t, outputs))


if __name__ == "__main__":
    if sys.argv[1] == "--echo-peer":
        echo_peer(sys.argv[2])
    else:
        print(json.dumps(hil_rtt(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 2000)))
