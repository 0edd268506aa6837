"""``cdpr-fcn hil serve``: the CDPR-HIL peer, hosting any co-simulation FMU behind a TCP socket.

The server listens (on loopback unless told otherwise) and serves one system at a time: a
connection that arrives while a master's session runs is refused with ERROR BUSY at once; one
that arrives while the previous session is ending (its master sent BYE or closed) waits until
that session has freed its model, at most ``BUSY_GRACE_S``. A session is

1. HELLO: interface hash and mode checked; the FMU is instantiated, ``fmi2SetupExperiment`` is
   called with the master's start/stop time, the forwarded settings are applied by name (an
   unknown name, an output, a wrong type or a value the FMU rejects is refused with
   PARAMETER_REFUSED naming the variable), then the FMU is initialized; WELCOME carries its
   input and output values;
2. STEP -> set inputs, ``fmi2DoStep``, REPLY with the outputs (a STEP whose time does not
   continue from the previous step's end is refused), until
3. BYE (``fmi2Terminate``, BYE back) or the connection ends.

Lossy mode (issue 22, for testing a master's handling of a bad link): with ``drop_rate`` > 0
or ``delay_rate`` > 0, each REPLY is, after its step was computed, dropped (never sent) with
probability ``drop_rate``, else sent ``delay_s`` late with probability ``delay_rate``; the
decisions come from ``seed`` (:func:`loss_plan`, the same in every session), so a run is
reproducible. The model always steps: a dropped REPLY is a frame lost on the way back, not a
step skipped. A delayed REPLY holds the link (the next STEP is read after it was sent, as in a
TCP stream). HELLO/WELCOME and BYE are never dropped or delayed.

Any protocol violation (bad magic, version, type, length, sequence number, malformed payload) is
answered with ERROR and ends the session; the FMU instance is freed and the server accepts the
next connection. Every connection, refusal and session end is logged (logger
``sims.hil.server``).
"""

from __future__ import annotations

import logging
import math
import random
import select
import shutil
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
    free,
)

from . import protocol as P
from .interface import fmu_interface

__all__ = ["HilServer", "serve", "loss_plan", "LossyOptions"]

LOG = logging.getLogger("sims.hil.server")
HELLO_TIMEOUT_S = 10.0  # a connection must send HELLO within this time
IDLE_TIMEOUT_S = 300.0  # and then a frame at least this often
# A new connection waits at most this long for a previous session that is ending: after its
# master sent BYE or closed, the session still frees its model, which takes longer on a loaded
# machine. (A session whose master is still there is refused with BUSY at once.)
BUSY_GRACE_S = 2.0
# a STEP continues the previous one when |time - (previous time + step size)| is at most this
# fraction of the previous step size (masters compute t_k as k h or by summing: a few ulps)
TIME_TOLERANCE = 1e-6


class LossyOptions:
    """The lossy mode's settings (module docstring), validated: ValueError naming the option."""

    def __init__(
        self, drop_rate: float = 0.0, delay_rate: float = 0.0, delay_s: float = 0.0, seed: int = 0
    ) -> None:
        for name, value in (("drop_rate", drop_rate), ("delay_rate", delay_rate)):
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
        if not (isinstance(delay_s, int | float) and math.isfinite(delay_s) and delay_s >= 0.0):
            raise ValueError(f"delay_s must be a finite number >= 0 s, got {delay_s!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.drop_rate = float(drop_rate)
        self.delay_rate = float(delay_rate)
        self.delay_s = float(delay_s)
        self.seed = seed

    @property
    def on(self) -> bool:
        """Whether any REPLY can be dropped or delayed."""
        return self.drop_rate > 0.0 or (self.delay_rate > 0.0 and self.delay_s > 0.0)

    def as_dict(self) -> dict[str, Any]:
        return {
            "drop_rate": self.drop_rate,
            "delay_rate": self.delay_rate,
            "delay_s": self.delay_s,
            "seed": self.seed,
        }


def loss_plan(options: LossyOptions) -> Any:
    """The lossy mode's decisions, one per REPLY in step order: ``"drop"``, ``"delay"`` or
    ``"send"`` (an endless generator; every REPLY draws two uniform numbers from
    ``random.Random(seed)``: the first < drop_rate drops it, else the second < delay_rate
    delays it, so the decision of step k depends only on the seed, the rates and k)."""
    rng = random.Random(options.seed)
    while True:
        u_drop, u_delay = rng.random(), rng.random()
        if u_drop < options.drop_rate:
            yield "drop"
        elif u_delay < options.delay_rate and options.delay_s > 0.0:
            yield "delay"
        else:
            yield "send"


class _Refused(Exception):
    """End the session with ERROR(code, message)."""

    def __init__(self, code: int, message: str, seq: int = 0) -> None:
        super().__init__(message)
        self.code = code
        self.seq = seq


class _Block:
    """Variables of one FMI type read or written in one call through preallocated arrays."""

    def __init__(self, slave: FMU2Slave, kind: str, items: list[tuple[int, int]], getter: bool):
        # items: (position in the wire vector, value reference)
        self.pos = [i for i, _ in items]
        self.n = len(items)
        ctype = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}[kind]
        self.vr = (fmi2ValueReference * self.n)(*[vr for _, vr in items])
        self.buf = (ctype * self.n)()
        self.kind = kind
        prefix = "fmi2Get" if getter else "fmi2Set"
        self.fn = slave._functions[prefix + kind]
        self.slave = slave


class HilServer:
    """The peer: hosts ``fmu`` and serves CDPR-HIL sessions on ``bind``:``port``.

    ``port`` 0 picks a free port (see :attr:`address`). ``mode`` is the mode this peer accepts
    (``lockstep`` or ``realtime``); a HELLO asking for the other one is refused. ``drop_rate``,
    ``delay_rate`` (probabilities 0..1), ``delay_s`` (s) and ``seed``: the lossy mode (module
    docstring; all 0: off, the default). :attr:`dropped` and :attr:`delayed` count the REPLY
    frames of the last session that were dropped or delayed.
    """

    def __init__(
        self,
        fmu: str | Path,
        bind: str = "127.0.0.1",
        port: int = 0,
        mode: str = "lockstep",
        *,
        hello_timeout: float = HELLO_TIMEOUT_S,
        idle_timeout: float = IDLE_TIMEOUT_S,
        drop_rate: float = 0.0,
        delay_rate: float = 0.0,
        delay_s: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.lossy = LossyOptions(drop_rate, delay_rate, delay_s, seed)
        self.dropped = 0
        self.delayed = 0
        if mode not in P.MODES:
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
        self.fmu_path = Path(fmu).resolve()
        if not self.fmu_path.is_file():
            raise FileNotFoundError(f"no FMU {self.fmu_path}")
        self.mode = mode
        self.hello_timeout = hello_timeout
        self.idle_timeout = idle_timeout
        self.md = read_model_description(str(self.fmu_path), validate=False)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.interface = fmu_interface(self.fmu_path)
        self.codec = P.StepCodec(self.interface.n_inputs, self.interface.n_outputs)
        self._workdir = tempfile.mkdtemp(prefix="cdpr-fcn-hil-serve-")
        self._unzip = extract(str(self.fmu_path), unzipdir=self._workdir)
        self._slave: FMU2Slave | None = None
        self._messages: list[tuple[int, str]] = []
        self._callbacks = self._make_callbacks()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((bind, port))
        except OSError:
            self._listener.close()
            shutil.rmtree(self._workdir, ignore_errors=True)
            raise
        self._listener.listen(4)
        self._closing = threading.Event()
        self._session_thread: threading.Thread | None = None
        self._session_conn: socket.socket | None = None
        self._session_ending = threading.Event()
        self.sessions = 0

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) the server listens on."""
        host, port = self._listener.getsockname()[:2]
        return host, port

    def info(self) -> dict[str, Any]:
        """What a client needs to know: address, FMU, mode, interface hash and size."""
        host, port = self.address
        return {
            "host": host,
            "port": port,
            "url": f"socket://{host}:{port}",
            "fmu": str(self.fmu_path),
            "model": self.md.coSimulation.modelIdentifier,
            "mode": self.mode,
            "interface_hash": self.interface.hash.hex(),
            "inputs": self.interface.n_inputs,
            "outputs": self.interface.n_outputs,
            "lossy": self.lossy.as_dict() if self.lossy.on else None,
        }

    # --- accept loop -----------------------------------------------------------------------

    def serve_forever(self) -> None:
        """Accept connections until :meth:`close` (one session at a time, in a worker thread)."""
        LOG.info(
            "serving %s on %s:%d (%s mode, interface %s)",
            self.fmu_path.name,
            *self.address,
            self.mode,
            self.interface.hash.hex()[:16],
        )
        self._listener.settimeout(0.2)
        while not self._closing.is_set():
            try:
                conn, addr = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._closing.is_set():
                    break
                raise
            peer = f"{addr[0]}:{addr[1]}"
            if not self._free_for_a_session():
                LOG.warning("refused %s: busy with another system", peer)
                self._refuse(conn, P.ErrorCode.BUSY, "this peer serves one system at a time")
                continue
            LOG.info("connection from %s", peer)
            self._session_conn = conn
            self._session_ending = threading.Event()
            self._session_thread = threading.Thread(
                target=self._session, args=(conn, peer), name=f"hil-session-{peer}", daemon=True
            )
            self._session_thread.start()

    def _free_for_a_session(self) -> bool:
        """No session, or one that is ending and has ended within ``BUSY_GRACE_S``.

        A session whose master is still connected (nothing pending on its socket, or the
        session reads what is) is busy: False at once. Pending input may be the master's close
        (EOF) that the session has not read yet: the session is watched until it reads it.
        """
        thread = self._session_thread
        deadline = time.monotonic() + BUSY_GRACE_S
        while thread is not None and thread.is_alive():
            if self._session_ending.is_set():  # it frees its model
                thread.join(timeout=max(0.0, deadline - time.monotonic()))
                return not thread.is_alive()
            if not self._input_pending() or time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def _input_pending(self) -> bool:
        conn = self._session_conn
        if conn is None:
            return True  # the session is closing its connection
        try:
            readable, _, _ = select.select([conn], [], [], 0.0)
        except (OSError, ValueError):  # closed meanwhile
            return True
        return bool(readable)

    def close(self) -> None:
        """Stop accepting, wait for the running session to end (at most a few s), clean up."""
        self._closing.set()
        try:
            self._listener.close()
        except OSError:
            pass
        conn = self._session_conn
        if conn is not None:
            try:
                conn.shutdown(socket.SHUT_RDWR)  # unblocks the session's recv
            except OSError:
                pass
        thread = self._session_thread
        if thread is not None:
            thread.join(timeout=5.0)
        shutil.rmtree(self._workdir, ignore_errors=True)

    def __enter__(self) -> HilServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _send_error(conn: socket.socket, code: int, message: str, seq: int = 0) -> None:
        try:
            conn.settimeout(1.0)
            conn.sendall(P.encode_frame(P.ERROR, seq, P.encode_error(code, message)))
        except OSError:
            pass

    @classmethod
    def _refuse(cls, conn: socket.socket, code: int, message: str, seq: int = 0) -> None:
        cls._send_error(conn, code, message, seq)
        conn.close()

    # --- FMU callbacks -----------------------------------------------------------------------

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        def logger(env, instance_name, status, category, message):  # noqa: ANN001 (C callback)
            text = message.decode("utf-8", "replace") if message else ""
            self._messages.append((int(status), text))
            if status >= 2:  # the first line (a Python FMU's message goes on with a traceback)
                first, _, rest = text.strip().partition("\n")
                LOG.warning("FMU: %s", first)
                if rest:
                    LOG.debug("FMU (continued): %s", rest)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        return callbacks

    def _fmu_log(self, since: int = 0) -> str:
        msgs = [m.splitlines()[0] if m else m for s, m in self._messages[since:] if s >= 2]
        return "; ".join(msgs[-3:]) or "no message logged"

    # --- one session -------------------------------------------------------------------------

    def _session(self, conn: socket.socket, peer: str) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        ending = self._session_ending
        reader = P.FrameReader(conn, {P.HELLO: P.MAX_HELLO_PAYLOAD, P.ERROR: P.MAX_ERROR_PAYLOAD})
        instantiated = False
        steps = 0
        t0 = time.monotonic()
        self.sessions += 1
        try:
            frame = reader.read(self.hello_timeout)
            if frame is None:
                raise _Refused(P.ErrorCode.TIMEOUT, f"no HELLO within {self.hello_timeout:g} s")
            self._check_not_error(frame)
            if frame.seq != 0:
                raise _Refused(
                    P.ErrorCode.BAD_SEQUENCE,
                    f"HELLO with sequence number {frame.seq}, expected 0",
                    frame.seq,
                )
            hello = P.decode_hello(frame.payload)
            self._check_hello(hello)
            self._messages.clear()
            # a fresh FMU2Slave per session: fmpy's freeInstance also unloads the library
            self._slave = FMU2Slave(
                guid=self.md.guid,
                unzipDirectory=self._unzip,
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=self.md.modelName,
            )
            self._slave.instantiate(callbacks=self._callbacks, loggingOn=True)
            instantiated = True
            blocks = self._start(hello)
            reader.limits.pop(P.HELLO)
            reader.set_limit(P.STEP, self.codec.step_payload, exact=True)
            reader.set_limit(P.BYE, 0, exact=True)
            LOG.info(
                "%s: %s initialized (%d settings, %s mode)",
                peer,
                self.md.modelName,
                len(hello.settings),
                "realtime" if hello.mode == P.MODE_REALTIME else "lockstep",
            )
            steps = self._run(conn, reader, blocks, hello.start_time)
            LOG.info("%s: BYE after %d steps in %.3f s", peer, steps, time.monotonic() - t0)
            if self.lossy.on:
                LOG.info(
                    "%s: lossy mode dropped %d and delayed %d of %d replies",
                    peer,
                    self.dropped,
                    self.delayed,
                    steps,
                )
        except _Refused as exc:
            LOG.warning("%s: refused: %s: %s", peer, P.ErrorCode.name(exc.code), exc)
            self._send_error(conn, exc.code, str(exc), exc.seq)
        except P.ProtocolError as exc:
            LOG.warning("%s: refused: %s", peer, exc)
            self._send_error(conn, exc.code, exc.args[0], exc.seq)
        except P.PeerError as exc:  # not answered (section 4): the session just ends
            LOG.warning("%s: the master reported %s", peer, exc)
        except (ConnectionError, OSError) as exc:
            LOG.warning("%s: connection lost: %s", peer, exc)
        except Exception as exc:  # a bug must not take the server down
            LOG.exception("%s: internal error", peer)
            self._send_error(conn, P.ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")
        finally:
            ending.set()
            if instantiated:
                try:
                    self._slave.freeInstance()
                except Exception:  # noqa: BLE001 - freeing must not hide the session's end
                    LOG.exception("%s: fmi2FreeInstance failed", peer)
            self._session_conn = None
            try:
                conn.close()
            except OSError:
                pass
            LOG.info("%s: session ended; ready for the next connection", peer)

    @staticmethod
    def _check_not_error(frame: P.Frame) -> None:
        if frame.type == P.ERROR:
            code, message = P.decode_error(frame.payload)
            raise P.PeerError(code, message, frame.seq)

    def _check_hello(self, hello: P.Hello) -> None:
        if hello.interface_hash != self.interface.hash:
            diff = P.interface_difference(self.interface, hello.interface_text)
            raise _Refused(
                P.ErrorCode.INTERFACE_MISMATCH,
                f"interface hash {hello.interface_hash.hex()[:16]}... does not match this peer's "
                f"{self.md.coSimulation.modelIdentifier} interface "
                f"{self.interface.hash.hex()[:16]}... ({diff})",
            )
        if (hello.n_inputs, hello.n_outputs) != (self.interface.n_inputs, self.interface.n_outputs):
            raise _Refused(P.ErrorCode.INTERFACE_MISMATCH, "input/output counts do not match")
        mode = "realtime" if hello.mode == P.MODE_REALTIME else "lockstep"
        if mode != self.mode:
            raise _Refused(
                P.ErrorCode.MODE_MISMATCH, f"this peer serves {self.mode} mode, HELLO asks {mode}"
            )

    def _start(self, hello: P.Hello) -> dict[str, list[_Block]]:
        """setupExperiment, settings, initialization; send nothing yet. Returns the I/O blocks."""
        s = self._slave
        try:
            s.setupExperiment(startTime=hello.start_time, stopTime=hello.stop_time)
        except Exception as exc:
            raise _Refused(
                P.ErrorCode.FMU_ERROR, f"fmi2SetupExperiment failed ({exc}): {self._fmu_log()}"
            ) from None
        for setting in hello.settings:
            self._apply(setting)
        try:
            s.enterInitializationMode()
            s.exitInitializationMode()
        except Exception as exc:
            raise _Refused(
                P.ErrorCode.FMU_ERROR, f"initialization failed ({exc}): {self._fmu_log()}"
            ) from None
        if any(status >= 3 for status, _ in self._messages):
            raise _Refused(
                P.ErrorCode.FMU_ERROR,
                f"{self.md.modelName} logged an error during initialization: {self._fmu_log()}",
            )
        blocks = {
            "in_set": self._blocks(self.interface.inputs, getter=False),
            "in_get": self._blocks(self.interface.inputs, getter=True),
            "out": self._blocks(self.interface.outputs, getter=True),
        }
        self._welcome_values = (
            self._read(blocks["in_get"], self.interface.n_inputs),
            self._read(blocks["out"], self.interface.n_outputs),
        )
        return blocks

    def _apply(self, setting: P.Setting) -> None:
        name = setting.name
        model = self.md.modelName
        v = self.variables.get(name)
        if v is None:
            raise _Refused(
                P.ErrorCode.PARAMETER_REFUSED,
                f"parameter {name!r} refused: {model} has no variable of that name",
            )
        if v.causality not in ("parameter", "input"):
            raise _Refused(
                P.ErrorCode.PARAMETER_REFUSED,
                f"parameter {name!r} refused: it is a {v.causality} of {model}, not a parameter "
                "or input",
            )
        kind = "Integer" if v.type == "Enumeration" else v.type
        if kind != setting.kind:
            raise _Refused(
                P.ErrorCode.PARAMETER_REFUSED,
                f"parameter {name!r} refused: {model} has it as {v.type}, the master sent "
                f"{setting.kind}",
            )
        before = len(self._messages)
        s = self._slave
        vr = [v.valueReference]
        try:
            if kind == "Real":
                s.setReal(vr, [float(setting.value)])
            elif kind == "Integer":
                s.setInteger(vr, [int(setting.value)])
            elif kind == "Boolean":
                s.setBoolean(vr, [bool(setting.value)])
            else:
                s.setString(vr, [str(setting.value)])
        except Exception as exc:
            raise _Refused(
                P.ErrorCode.PARAMETER_REFUSED,
                f"parameter {name!r} = {setting.value!r} refused by {model}: {exc} "
                f"({self._fmu_log(before)})",
            ) from None
        if any(status >= 3 for status, _ in self._messages[before:]):
            raise _Refused(
                P.ErrorCode.PARAMETER_REFUSED,
                f"parameter {name!r} = {setting.value!r} refused by {model}: "
                f"{self._fmu_log(before)}",
            )

    def _blocks(self, variables: tuple[P.InterfaceVariable, ...], getter: bool) -> list[_Block]:
        groups: dict[str, list[tuple[int, int]]] = {}
        for i, iv in enumerate(variables):
            groups.setdefault(iv.type, []).append((i, self.variables[iv.name].valueReference))
        return [_Block(self._slave, kind, items, getter) for kind, items in groups.items()]

    def _read(self, blocks: list[_Block], n: int) -> list[float]:
        values = [0.0] * n
        component = self._slave.component
        for b in blocks:
            status = b.fn(component, b.vr, b.n, b.buf)
            if status > 1:
                raise _Refused(P.ErrorCode.FMU_ERROR, f"fmi2Get{b.kind} failed: {self._fmu_log()}")
            for j, pos in enumerate(b.pos):
                values[pos] = float(b.buf[j])
        return values

    def _run(
        self, conn: socket.socket, reader: P.FrameReader, blocks: dict, start_time: float
    ) -> int:
        """WELCOME, then STEP/REPLY until BYE; returns the number of steps.

        Per frame, after the header checks of the reader (magic, version, type, length): an
        ERROR from the master ends the session, then the sequence number, then the payload
        (finite time, step size > 0, time continuing from the previous step's end).
        """
        inputs, outputs = self._welcome_values
        conn.sendall(
            P.encode_frame(P.WELCOME, 0, P.encode_welcome(self.interface.hash, inputs, outputs))
        )
        component = self._slave.component
        do_step = self._slave._functions["fmi2DoStep"]
        codec = self.codec
        in_blocks = blocks["in_set"]
        out_blocks = blocks["out"]
        n_out = self.interface.n_outputs
        single_real_in = len(in_blocks) == 1 and in_blocks[0].kind == "Real"
        single_real_out = len(out_blocks) == 1 and out_blocks[0].kind == "Real"
        expected = 1
        steps = 0
        t_next, h_prev = start_time, None
        lossy = self.lossy
        plan = loss_plan(lossy) if lossy.on else None
        self.dropped = self.delayed = 0
        while True:
            frame = reader.read(self.idle_timeout)
            if frame is None:
                raise _Refused(
                    P.ErrorCode.TIMEOUT, f"no frame for {self.idle_timeout:g} s; closing"
                )
            self._check_not_error(frame)
            if frame.seq != expected:
                raise _Refused(
                    P.ErrorCode.BAD_SEQUENCE,
                    f"{P.MESSAGE_NAMES[frame.type]} with sequence number {frame.seq} out of "
                    f"order, expected {expected}",
                    frame.seq,
                )
            expected += 1
            if frame.type == P.BYE:
                self._bye(conn, frame.seq)
                return steps
            t, h, values = codec.decode_step(frame.payload)
            self._check_step_time(t, h, t_next, h_prev, frame.seq)
            t_next, h_prev = t + h, h
            if single_real_in:  # the common case, without the per-value loop
                b = in_blocks[0]
                b.buf[:] = values
                if b.fn(component, b.vr, b.n, b.buf) > 1:
                    raise self._fmu_failed("fmi2SetReal", t, frame.seq)
            else:
                self._set_inputs(in_blocks, values, t, frame.seq)
            if do_step(component, t, h, 1) > 1:
                raise self._fmu_failed("fmi2DoStep", t, frame.seq)
            if single_real_out:
                b = out_blocks[0]
                if b.fn(component, b.vr, b.n, b.buf) > 1:
                    raise self._fmu_failed("fmi2GetReal", t, frame.seq)
                out = b.buf
            else:
                out = self._get_outputs(out_blocks, n_out, t, frame.seq)
            steps += 1
            if plan is not None:
                what = next(plan)
                if what == "drop":
                    self.dropped += 1
                    continue
                if what == "delay":
                    self.delayed += 1
                    time.sleep(lossy.delay_s)
            conn.sendall(codec.reply_frame(frame.seq, t, out))

    def _bye(self, conn: socket.socket, seq: int) -> None:
        """fmi2Terminate, then BYE back."""
        try:
            self._slave.terminate()
        except Exception as exc:
            raise _Refused(
                P.ErrorCode.FMU_ERROR, f"fmi2Terminate failed ({exc}): {self._fmu_log()}"
            ) from None
        conn.sendall(P.encode_frame(P.BYE, seq))

    @staticmethod
    def _check_step_time(t: float, h: float, t_next: float, h_prev: float | None, seq: int) -> None:
        """A finite time, a step size > 0, and the time continuing (docs/hil-protocol.md, 4)."""
        if not (math.isfinite(t) and math.isfinite(h) and h > 0.0):
            raise _Refused(P.ErrorCode.MALFORMED, f"STEP with time {t!r} and step size {h!r}", seq)
        if abs(t - t_next) > TIME_TOLERANCE * (h if h_prev is None else h_prev):
            after = "the start time" if h_prev is None else "the previous step's end"
            raise _Refused(
                P.ErrorCode.MALFORMED,
                f"STEP time {t!r} s does not continue from {after}, {t_next!r} s: a jump in time "
                "is refused (the model cannot go back or skip)",
                seq,
            )

    def _set_inputs(self, blocks: list[_Block], values: Any, t: float, seq: int) -> None:
        component = self._slave.component
        for b in blocks:
            for j, pos in enumerate(b.pos):
                b.buf[j] = values[pos] if b.kind == "Real" else int(values[pos])
            if b.fn(component, b.vr, b.n, b.buf) > 1:
                raise self._fmu_failed(f"fmi2Set{b.kind}", t, seq)

    def _get_outputs(self, blocks: list[_Block], n_out: int, t: float, seq: int) -> list[float]:
        component = self._slave.component
        out = [0.0] * n_out
        for b in blocks:
            if b.fn(component, b.vr, b.n, b.buf) > 1:
                raise self._fmu_failed(f"fmi2Get{b.kind}", t, seq)
            for j, pos in enumerate(b.pos):
                out[pos] = float(b.buf[j])
        return out

    def _fmu_failed(self, what: str, t: float, seq: int) -> _Refused:
        return _Refused(
            P.ErrorCode.FMU_ERROR,
            f"{self.md.modelName} failed in {what} at t = {t:.6g} s: {self._fmu_log()}",
            seq,
        )


def serve(
    fmu: str | Path,
    bind: str = "127.0.0.1",
    port: int = 0,
    mode: str = "lockstep",
    ready: Any = None,
    *,
    drop_rate: float = 0.0,
    delay_rate: float = 0.0,
    delay_s: float = 0.0,
    seed: int = 0,
) -> None:
    """Run a :class:`HilServer` until interrupted (SIGINT/SIGTERM); ``ready(info)`` is called
    once it listens. ``drop_rate``, ``delay_rate``, ``delay_s``, ``seed``: the lossy mode
    (:class:`HilServer`)."""
    import signal

    server = HilServer(
        fmu,
        bind,
        port,
        mode,
        drop_rate=drop_rate,
        delay_rate=delay_rate,
        delay_s=delay_s,
        seed=seed,
    )

    def stop(signum: int, frame: Any) -> None:
        server._closing.set()

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        if ready is not None:
            ready(server.info())
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.close()
        LOG.info("server stopped")
