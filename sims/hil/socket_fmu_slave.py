"""The generic socket slave: an FMU whose variables mirror another FMU's, computed by a peer.

:func:`sims.hil.build.build_socket_fmu` generates, per mirrored FMU, a one-class script deriving
from :class:`SocketSlave` and bundles this module, :mod:`protocol`, ``fmu_common`` and the
interface description ``hil_interface.json`` into the socket FMU's ``resources/``. At
instantiation the slave reads the description and registers the same variables (names, types,
causality, variability, units, start values) plus its own parameters ``host``, ``port``,
``mode``, ``timeout_ms``, ``max_misses`` and the Integer output ``hil_misses``, and after those
(issue 22) the Boolean output ``f_valid``, the Integer output ``frames_lost`` and the Integer
parameter ``reply_timeout_ms``.

Life cycle (see ``docs/hil-protocol.md``): every parameter or start value the master sets before
``fmi2ExitInitializationMode`` is remembered; at ``fmi2ExitInitializationMode`` the slave
connects, sends HELLO with them and takes the peer's initial outputs from WELCOME. Each
``fmi2DoStep`` sends STEP with all inputs and waits for REPLY: lockstep mode waits up to
``timeout_ms`` and fails otherwise; real-time mode paces the steps to the wall clock and holds
the last outputs on a missed deadline, failing after ``max_misses`` consecutive misses.
A lost frame (issue 22; a lossy peer, ``cdpr-fcn hil serve`` with a drop or delay rate): with
``reply_timeout_ms`` > 0, a lockstep step whose REPLY does not arrive within it holds the last
outputs (the forces of the previous step) instead of failing, and sends the next STEP; replies
that arrive after their step (stale, or repeated: a sequence number already past) are discarded.
``f_valid`` is false in a step whose outputs are held (its frame lost or late: lockstep beyond
``reply_timeout_ms``, real-time beyond the deadline ``timeout_ms``) and true otherwise;
``frames_lost`` counts those steps since initialization. ``reply_timeout_ms`` = 0 (the default)
keeps lockstep lossless: wait up to ``timeout_ms``, then fail.
``fmi2Terminate`` sends BYE. Any failure is logged with status error and fails the step
(fmi2Discard, see ``fmu_common``); the socket is closed when the instance is freed or reset
(:meth:`SocketSlave.release`, called by the FMI shim; without it, at garbage collection).

This module is bundled into FMUs: it imports only the standard library, pythonfmu, fmu_common
and its sibling ``protocol`` (relative import, so it works as ``sims.hil`` and as the bundled
``cdpr_hil``).
"""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path
from typing import Any

from pythonfmu import Boolean, Integer, String
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability

from fmu_common import FmuSlave
from fmu_common.slave import RealWithUnit

from . import protocol as P

__all__ = [
    "SocketSlave",
    "HilError",
    "INTERFACE_FILE",
    "EXTRA_PARAMETERS",
    "EXTRA_OUTPUTS",
    "LINK_OUTPUTS",
]

INTERFACE_FILE = "hil_interface.json"
EXTRA_PARAMETERS = ("host", "port", "mode", "timeout_ms", "max_misses", "reply_timeout_ms")
EXTRA_OUTPUTS = ("hil_misses",)
# Outputs of the socket FMU unless the mirrored FMU has a variable of that name: the FCN
# controller's input f_valid (a socket FMU mirroring the controller mirrors that input; the
# link's state is an output of the socket FMU standing for the plant).
LINK_OUTPUTS = ("f_valid", "frames_lost")
# ASSUMPTION: reply_timeout_ms defaults to 0 (loss tolerance off in lockstep). Lockstep is the
# deterministic mode: over TCP a frame is never lost, only late, and a lateness in lockstep is
# the machine's load, not the link's; a wall-clock timeout would make its results depend on the
# load (a 2-core machine under a test suite pauses a process for 10-100 ms). A lossy peer is a
# deliberate test set-up, and its user sets reply_timeout_ms: docs/hil-protocol.md suggests
# 50 ms (above a loopback round trip with a Python FMU, 0.1-1 ms, and short scheduling pauses;
# a lost frame then costs 50 ms of wall time).
REPLY_TIMEOUT_MS = 0
# connect, handshake and BYE wait at least this long in real-time mode, where timeout_ms is the
# per-step deadline (the peer instantiates and initializes its FMU during the handshake)
HANDSHAKE_MIN_S = 10.0
MAX_LOGGED_MISSES = 10


class HilError(RuntimeError):
    """The exchange with the peer failed (connection, timeout, protocol, peer's error)."""


_TYPES = {"Integer": Integer, "Boolean": Boolean, "String": String}


class SocketSlave(FmuSlave):
    """Mirrors the variables described in ``resources/hil_interface.json``; a peer computes."""

    description = "Socket FMU: exchanges the mirrored FMU's inputs and outputs with a peer"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        desc = json.loads(Path(self.resources, INTERFACE_FILE).read_text(encoding="utf-8"))
        self.interface_description = desc
        self.mirrored_model = desc["model_name"]
        self._values: dict[str, Any] = {}
        self._kinds: dict[str, str] = {}
        self._in: list[float] = []
        self._out: list[float] = []
        self._set_early: dict[str, Any] = {}  # name -> value set before initialization
        self._initialized = False
        wire: list[P.InterfaceVariable] = []
        for v in desc["variables"]:
            self._mirror(v)
            if v["causality"] in ("input", "output"):
                wire.append(P.InterfaceVariable(v["causality"], v["type"], v["name"], v["unit"]))
        # the robot of the mirrored FMU (another robot than the Mini): part of the interface
        self.interface = P.Interface.from_variables(wire, desc.get("wire_robot"))
        self.add_parameter("host", "127.0.0.1", description="HIL peer host name or address")
        self.add_parameter("port", 0, description="HIL peer TCP port (must be set)")
        self.add_parameter("mode", "lockstep", description="lockstep or realtime")
        self.add_parameter(
            "timeout_ms",
            10000,
            description="lockstep: max wait for a reply; realtime: per-step deadline (ms)",
        )
        self.add_parameter(
            "max_misses", 10, description="realtime: consecutive missed deadlines that end the run"
        )
        self.add_output("hil_misses", 0, description="realtime: missed deadlines so far")
        # issue 22, after every variable above so that no value reference moves
        self._valid = True
        self._lost_count = 0
        mirrored = {v["name"] for v in desc["variables"]}
        link_outputs = (
            (Boolean, "f_valid", "false in a step whose reply frame was lost or late", "_valid"),
            (
                Integer,
                "frames_lost",
                "steps whose reply was lost or late, since initialization",
                "_lost_count",
            ),
        )
        for kind, name, text, attr in link_outputs:
            if name not in mirrored:
                self.register_variable(
                    kind(
                        name,
                        causality=Fmi2Causality.output,
                        variability=Fmi2Variability.discrete,
                        initial=Fmi2Initial.calculated,
                        description=text,
                        getter=lambda attr=attr: getattr(self, attr),
                    ),
                    nested=False,
                )
        self.add_parameter(
            "reply_timeout_ms",
            REPLY_TIMEOUT_MS,
            description="lockstep: a reply later than this is lost, the outputs held (0: off)",
        )
        self._sock: socket.socket | None = None
        self._reader: P.FrameReader | None = None
        self._codec = P.StepCodec(self.interface.n_inputs, self.interface.n_outputs)
        self._seq = 0
        self._consecutive = 0
        self.hil_stale = 0
        self.hil_late_starts = 0
        self.hil_steps = 0
        self._t0_wall = 0.0

    # --- variables ---------------------------------------------------------------------------

    def _mirror(self, v: dict[str, Any]) -> None:
        name, kind, causality = v["name"], v["type"], v["causality"]
        self._kinds[name] = kind
        if causality == "input":
            index = len(self._in)
            self._in.append(_to_float(kind, v["start"]))

            def getter() -> Any:
                return _from_float(kind, self._in[index])

            def setter(value: Any) -> None:
                self._in[index] = _to_float(kind, value)
                if not self._initialized:
                    self._set_early[name] = _from_float(kind, self._in[index])

        elif causality == "output":
            index = len(self._out)
            start = v.get("start")
            self._out.append(_to_float(kind, start if start is not None else 0))

            def getter() -> Any:
                return _from_float(kind, self._out[index])

            setter = None
        else:  # parameter
            self._values[name] = _typed(kind, v["start"])

            def getter() -> Any:
                return self._values[name]

            def setter(value: Any) -> None:
                if self._initialized:
                    raise HilError(
                        f"parameter {name} changed after initialization: protocol version 1 "
                        "forwards parameters only in the handshake"
                    )
                self._values[name] = _typed(kind, value)
                self._set_early[name] = self._values[name]

        common = dict(
            causality=Fmi2Causality[causality],
            variability=Fmi2Variability[v["variability"]],
            initial=Fmi2Initial[v["initial"]] if v.get("initial") else None,
            description=v.get("description") or None,
            getter=getter,
            setter=setter,
        )
        if kind == "Real":
            var = RealWithUnit(name, unit=v.get("unit"), **common)
        else:
            var = _TYPES[kind](name, **common)
        self.register_variable(var, nested=False)

    # --- FmuSlave hooks ----------------------------------------------------------------------

    def initialize(self, start_time: float) -> None:
        """Connect to the peer, send HELLO with the early settings, take WELCOME's outputs."""
        self._initialized = True
        if self.mode not in P.MODES:
            raise HilError(f"parameter mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        if not 0 < self.port < 65536:
            raise HilError(f"parameter port must be set to the peer's TCP port, got {self.port}")
        if self.timeout_ms < 1:
            raise HilError(f"parameter timeout_ms must be >= 1, got {self.timeout_ms}")
        if self.max_misses < 1:
            raise HilError(f"parameter max_misses must be >= 1, got {self.max_misses}")
        if self.reply_timeout_ms < 0:
            raise HilError(f"parameter reply_timeout_ms must be >= 0, got {self.reply_timeout_ms}")
        self._lossy = self.reply_timeout_ms > 0 and self.mode == "lockstep"
        self._valid = True
        self._lost_count = 0
        self._realtime = self.mode == "realtime"
        self._timeout = self.timeout_ms / 1000.0
        slow = max(self._timeout, HANDSHAKE_MIN_S) if self._realtime else self._timeout
        self._slow_timeout = slow
        where = f"{self.host}:{self.port}"
        try:
            sock = socket.create_connection((self.host, self.port), timeout=slow)
        except ConnectionRefusedError:
            raise HilError(
                f"cannot connect to the HIL peer at {where}: connection refused (is "
                "`cdpr-fcn hil serve` running there?)"
            ) from None
        except TimeoutError:
            raise HilError(
                f"cannot connect to the HIL peer at {where}: no answer in {slow:g} s"
            ) from None
        except OSError as exc:
            raise HilError(f"cannot connect to the HIL peer at {where}: {exc}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._reader = P.FrameReader(
            sock,
            {
                P.WELCOME: P.welcome_payload_size(
                    self.interface.n_inputs, self.interface.n_outputs
                ),
                P.ERROR: P.MAX_ERROR_PAYLOAD,
            },
            exact={P.WELCOME},
        )
        settings = [
            P.Setting(name, self._kinds[name], value) for name, value in self._set_early.items()
        ]
        hello = P.Hello(
            interface_hash=self.interface.hash,
            mode=P.MODES[self.mode],
            timeout_ms=int(self.timeout_ms),
            max_misses=int(self.max_misses),
            start_time=start_time,
            stop_time=self.stop_time,
            n_inputs=self.interface.n_inputs,
            n_outputs=self.interface.n_outputs,
            interface_text=self.interface.text,
            settings=settings,
        )
        self._seq = 0
        self._send(P.encode_frame(P.HELLO, 0, P.encode_hello(hello)), "HELLO")
        frame = self._receive(slow, "WELCOME", start_time)
        if frame is None:
            raise HilError(
                f"the HIL peer at {where} did not answer HELLO within {slow:g} s "
                "(timeout_ms); is it a CDPR-HIL peer?"
            )
        if frame.seq != 0:
            raise HilError(f"WELCOME with sequence number {frame.seq}, expected 0")
        try:
            digest, inputs, outputs = P.decode_welcome(
                frame.payload, self.interface.n_inputs, self.interface.n_outputs
            )
        except P.ProtocolError as exc:
            raise HilError(f"invalid WELCOME from the HIL peer: {exc}") from None
        if digest != self.interface.hash:
            raise HilError("the peer's WELCOME carries another interface hash than ours")
        self._in[:] = inputs  # the peer's exact start values (XML start values are rounded)
        self._out[:] = outputs
        self._reader.set_limit(P.REPLY, self._codec.reply_payload, exact=True)
        self._reader.limits.pop(P.WELCOME)
        self._t0_wall = time.monotonic()

    def step(self, current_time: float, step_size: float) -> None:
        """One STEP/REPLY exchange (see the module docstring for the two modes)."""
        if self._sock is None:
            raise HilError("fmi2DoStep before a successful fmi2ExitInitializationMode")
        self._seq += 1
        seq = self._seq
        frame_bytes = self._codec.step_frame(seq, current_time, step_size, self._in)
        self._valid = True
        if self._lossy:
            self._send(frame_bytes, "STEP")
            self._lossy_reply(seq, current_time)
            self.hil_steps += 1
            return
        if not self._realtime:
            self._send(frame_bytes, "STEP")
            frame = self._receive(self._timeout, "REPLY", current_time)
            if frame is None:
                raise HilError(
                    f"no REPLY to step {seq} (t = {current_time:.6g} s) within timeout_ms = "
                    f"{self.timeout_ms} ms: the peer does not answer"
                )
            if frame.seq != seq:
                raise self._abort(
                    P.ErrorCode.BAD_SEQUENCE,
                    f"REPLY with sequence number {frame.seq} out of order, expected {seq}",
                    frame.seq,
                )
            self._apply_reply(frame, current_time)
            self.hil_steps += 1
            return
        # real-time: start the step no earlier than its wall-clock time
        target = self._t0_wall + (current_time - self.start_time)
        now = time.monotonic()
        if now < target:
            if target - now > 0.002:
                time.sleep(target - now - 0.001)
            while time.monotonic() < target:
                pass
        elif now > target + step_size:
            self.hil_late_starts += 1
        self._send(frame_bytes, "STEP")
        deadline = time.monotonic() + self._timeout
        while True:
            frame = self._receive(max(deadline - time.monotonic(), 0.0), "REPLY", current_time)
            if frame is None:
                self._miss(seq, current_time)
                break
            if frame.seq == seq:
                self._apply_reply(frame, current_time)
                self._consecutive = 0
                break
            if frame.seq < seq:
                self.hil_stale += 1  # a reply that missed its deadline: discarded
                continue
            raise self._abort(
                P.ErrorCode.BAD_SEQUENCE,
                f"REPLY with sequence number {frame.seq} out of order, expected {seq}",
                frame.seq,
            )
        self.hil_steps += 1

    def _lossy_reply(self, seq: int, current_time: float) -> None:
        """Lockstep with ``reply_timeout_ms``: the REPLY of step ``seq``, or the last outputs
        held if it does not come in time; stale replies (earlier steps) discarded."""
        deadline = time.monotonic() + self.reply_timeout_ms / 1000.0
        while True:
            frame = self._receive(max(deadline - time.monotonic(), 0.0), "REPLY", current_time)
            if frame is None:
                self._lost(seq, current_time, f"reply_timeout_ms = {self.reply_timeout_ms} ms")
                return
            if frame.seq == seq:
                self._apply_reply(frame, current_time)
                return
            if frame.seq < seq:
                self.hil_stale += 1  # the late reply of a lost step, or a repeated one
                continue
            raise self._abort(
                P.ErrorCode.BAD_SEQUENCE,
                f"REPLY with sequence number {frame.seq} out of order, expected {seq}",
                frame.seq,
            )

    def _lost(self, seq: int, current_time: float, why: str) -> None:
        """The reply of step ``seq`` was lost or late: outputs held, f_valid false, counted."""
        self._valid = False
        self._lost_count += 1
        if self._lost_count <= MAX_LOGGED_MISSES and self._lossy:
            self.log(
                f"[{self.instance_name}] no REPLY to step {seq} (t = {current_time:.6g} s) within "
                f"{why}: holding the last outputs ({self._lost_count} lost so far)",
                Fmi2Status.warning,
            )

    def _apply_reply(self, frame: P.Frame, current_time: float) -> None:
        t, outputs = self._codec.decode_reply(frame.payload)
        if t != current_time:
            raise self._abort(
                P.ErrorCode.MALFORMED,
                f"REPLY for t = {t!r} s, expected t = {current_time!r} s",
                frame.seq,
            )
        self._out[:] = outputs

    def _miss(self, seq: int, current_time: float) -> None:
        self._lost(seq, current_time, f"the deadline timeout_ms = {self.timeout_ms} ms")
        self.hil_misses += 1
        self._consecutive += 1
        if self._consecutive >= self.max_misses:
            raise HilError(
                f"{self._consecutive} consecutive missed deadlines (max_misses = "
                f"{self.max_misses}, timeout_ms = {self.timeout_ms}) at step {seq}, "
                f"t = {current_time:.6g} s; {self.hil_misses} missed in total"
            )
        if self.hil_misses <= MAX_LOGGED_MISSES:
            self.log(
                f"[{self.instance_name}] missed deadline of step {seq} (t = {current_time:.6g} s"
                f", {self.timeout_ms} ms): holding the last outputs ({self._consecutive} in a row)",
                Fmi2Status.warning,
            )

    def terminate(self) -> None:
        """Send BYE, wait briefly for the peer's BYE, close; log the real-time statistics."""
        if self._realtime_summary_due():
            self.log(
                f"[{self.instance_name}] real-time HIL: {self.hil_steps} steps, "
                f"{self.hil_misses} missed deadlines ({self.timeout_ms} ms), {self.hil_stale} late "
                f"replies discarded, {self.hil_late_starts} steps started behind the wall clock",
                Fmi2Status.warning if self.hil_misses else Fmi2Status.ok,
            )
        if self._initialized and getattr(self, "_lossy", False):
            self.log(
                f"[{self.instance_name}] lockstep with reply_timeout_ms = "
                f"{self.reply_timeout_ms}: {self.hil_steps} steps, {self._lost_count} replies "
                f"lost or late (outputs held), {self.hil_stale} late replies discarded",
                Fmi2Status.warning if self._lost_count else Fmi2Status.ok,
            )
        sock = self._sock
        if sock is None:
            return
        try:
            self._seq += 1
            sock.sendall(P.encode_frame(P.BYE, self._seq))
            self._reader.set_limit(P.BYE, 0, exact=True)
            wait = min(self._slow_timeout, 2.0)
            end = time.monotonic() + wait
            while True:
                frame = self._reader.read(max(end - time.monotonic(), 0.0))
                if frame is None or frame.type == P.BYE:
                    break
        except (OSError, P.ProtocolError):
            pass  # the run is over; the peer cleans up when the connection closes
        finally:
            self._close()

    def _realtime_summary_due(self) -> bool:
        return self._initialized and getattr(self, "_realtime", False)

    # --- I/O helpers ------------------------------------------------------------------------

    def _send(self, data: bytes, what: str) -> None:
        try:
            self._sock.sendall(data)
        except OSError as exc:
            raise HilError(f"sending {what} to the HIL peer failed: {exc}") from None

    def _receive(self, timeout: float, what: str, t: float) -> P.Frame | None:
        try:
            frame = self._reader.read(timeout)
        except ConnectionError as exc:
            raise HilError(
                f"the HIL peer closed the connection while we waited for {what} "
                f"(t = {t:.6g} s): {exc}"
            ) from None
        except OSError as exc:
            raise HilError(f"receiving {what} from the HIL peer failed: {exc}") from None
        except P.ProtocolError as exc:
            raise self._abort(
                exc.code, f"invalid frame from the HIL peer instead of {what}: {exc}", exc.seq
            ) from None
        if frame is not None and frame.type == P.ERROR:
            code, message = P.decode_error(frame.payload)
            raise HilError(
                f"the HIL peer refused (waiting for {what}, t = {t:.6g} s): "
                f"{P.ErrorCode.name(code)}: {message}"
            )
        return frame

    def _abort(self, code: int, message: str, seq: int = 0) -> HilError:
        """Tell the peer what is wrong (ERROR, best effort), close; the error to raise."""
        sock = self._sock
        if sock is not None:
            try:
                sock.settimeout(0.5)
                sock.sendall(P.encode_frame(P.ERROR, seq, P.encode_error(code, message)))
            except OSError:
                pass
            self._close()
        return HilError(message)

    def _close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass

    def release(self) -> None:
        """Freed or reset by the host (through the FMI shim): close the connection now, so that
        the peer's session ends (and it accepts the next system) without waiting for Python's
        garbage collection of this object; see :meth:`fmu_common.FmuSlave.release`."""
        self._close()

    def __del__(self) -> None:  # without the shim (win64): at garbage collection
        if getattr(self, "_sock", None) is not None:
            self._close()


def _to_float(kind: str, value: Any) -> float:
    if kind == "Boolean":
        return 1.0 if value else 0.0
    if kind == "Integer":
        return float(int(value))
    return float(value)


def _from_float(kind: str, value: float) -> Any:
    if kind == "Boolean":
        return value != 0.0
    if kind == "Integer":
        return int(value)
    return value


def _typed(kind: str, value: Any) -> Any:
    if kind == "Real":
        return float(value)
    if kind == "Integer":
        return int(value)
    if kind == "Boolean":
        return bool(value)
    return str(value)
