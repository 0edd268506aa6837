"""The CDPR-HIL wire protocol, version 1: framing, message types, encoding and decoding.

The normative description is ``docs/hil-protocol.md``; this module implements it with
:mod:`struct` only (no pickle, no JSON on the wire). All integers and floats are little-endian;
every value exchanged per step is an IEEE 754 float64.

A frame is a 16-byte header followed by ``length`` bytes of payload::

    offset size  field
    0      4     magic    b"CHIL"
    4      1     version  1
    5      1     type     HELLO=1 WELCOME=2 STEP=3 REPLY=4 ERROR=5 BYE=6
    6      2     flags    0 (reserved; ignored by receivers)
    8      4     seq      uint32 sequence number
    12     4     length   uint32 payload length in bytes

This module must only import the standard library: it is bundled into every socket FMU.
"""

from __future__ import annotations

import hashlib
import math
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "MAGIC",
    "VERSION",
    "HEADER",
    "HELLO",
    "WELCOME",
    "STEP",
    "REPLY",
    "ERROR",
    "BYE",
    "MESSAGE_NAMES",
    "MODE_LOCKSTEP",
    "MODE_REALTIME",
    "MODES",
    "MAX_HELLO_PAYLOAD",
    "MAX_ERROR_PAYLOAD",
    "ErrorCode",
    "ProtocolError",
    "PeerError",
    "Frame",
    "Hello",
    "Setting",
    "InterfaceVariable",
    "Interface",
    "encode_frame",
    "decode_header",
    "encode_hello",
    "decode_hello",
    "encode_welcome",
    "decode_welcome",
    "welcome_payload_size",
    "encode_error",
    "decode_error",
    "StepCodec",
    "FrameReader",
]

MAGIC = b"CHIL"
VERSION = 1
HEADER = struct.Struct("<4sBBHII")
assert HEADER.size == 16

HELLO, WELCOME, STEP, REPLY, ERROR, BYE = 1, 2, 3, 4, 5, 6
MESSAGE_NAMES = {
    HELLO: "HELLO",
    WELCOME: "WELCOME",
    STEP: "STEP",
    REPLY: "REPLY",
    ERROR: "ERROR",
    BYE: "BYE",
}

MODE_LOCKSTEP, MODE_REALTIME = 0, 1
MODES = {"lockstep": MODE_LOCKSTEP, "realtime": MODE_REALTIME}

MAX_HELLO_PAYLOAD = 1 << 20  # 1 MiB: interface text and settings
MAX_ERROR_PAYLOAD = 8 + 4096  # code, reserved, length, at most 4096 bytes of message
MAX_NAME_BYTES = 1024
MAX_STRING_BYTES = 65536

KIND_REAL, KIND_INTEGER, KIND_BOOLEAN, KIND_STRING = 1, 2, 3, 4
KIND_NAMES = {
    KIND_REAL: "Real",
    KIND_INTEGER: "Integer",
    KIND_BOOLEAN: "Boolean",
    KIND_STRING: "String",
}
KINDS = {v: k for k, v in KIND_NAMES.items()}

INTERFACE_HEADER_LINE = "cdpr-hil-interface 1"
#: the interface text's optional second line: ``robot <SHA-256 of the robot file> <name>``
ROBOT_LINE = "robot"


class ErrorCode:
    """Codes of the ERROR message (uint16)."""

    BAD_MAGIC = 1
    BAD_VERSION = 2
    BAD_TYPE = 3
    BAD_LENGTH = 4
    BAD_SEQUENCE = 5
    INTERFACE_MISMATCH = 6
    PARAMETER_REFUSED = 7
    MODE_MISMATCH = 8
    BUSY = 9
    FMU_ERROR = 10
    MALFORMED = 11
    TIMEOUT = 12
    INTERNAL = 13

    NAMES = {
        1: "BAD_MAGIC",
        2: "BAD_VERSION",
        3: "BAD_TYPE",
        4: "BAD_LENGTH",
        5: "BAD_SEQUENCE",
        6: "INTERFACE_MISMATCH",
        7: "PARAMETER_REFUSED",
        8: "MODE_MISMATCH",
        9: "BUSY",
        10: "FMU_ERROR",
        11: "MALFORMED",
        12: "TIMEOUT",
        13: "INTERNAL",
    }

    @classmethod
    def name(cls, code: int) -> str:
        """The symbolic name of ``code`` (``"code 77"`` for an unknown one)."""
        return cls.NAMES.get(code, f"code {code}")


class ProtocolError(Exception):
    """A frame or payload that violates the protocol; ``code`` is an :class:`ErrorCode`."""

    def __init__(self, code: int, message: str, seq: int = 0) -> None:
        super().__init__(message)
        self.code = code
        self.seq = seq

    def __str__(self) -> str:
        return f"{ErrorCode.name(self.code)}: {self.args[0]}"


class PeerError(Exception):
    """The other side sent an ERROR message (``code``, ``message``).

    Its text is ``"<CODE>: <message>"``; who sent it (the master or the peer) is for the
    receiver to say.
    """

    def __init__(self, code: int, message: str, seq: int = 0) -> None:
        super().__init__(message)
        self.code = code
        self.seq = seq

    def __str__(self) -> str:
        return f"{ErrorCode.name(self.code)}: {self.args[0]}"


@dataclass(frozen=True)
class Frame:
    """A decoded frame: message type, sequence number, raw payload."""

    type: int
    seq: int
    payload: bytes


# --- interface description ----------------------------------------------------------------------


@dataclass(frozen=True)
class InterfaceVariable:
    """One exchanged variable: causality ``input``/``output``, FMI type, name, unit (or None)."""

    causality: str
    type: str
    name: str
    unit: str | None = None

    def line(self) -> str:
        """The canonical text line of this variable (see the protocol document)."""
        return f"{self.causality} {self.type} {self.name} {self.unit or '-'}"


@dataclass(frozen=True)
class Interface:
    """The exchanged variables in wire order: inputs (STEP values) then outputs (REPLY values).

    ``robot``: the robot the FMU was built for, ``"<SHA-256 of its file> <name>"`` (the name's
    whitespace as ``_``), for an FMU built for another robot than the IPAnema Mini (None: the
    Mini's FMUs and FMUs that record no robot). It is part of the interface text and so of the
    hash: a socket FMU mirroring one robot's FMU cannot drive a peer serving another robot's,
    even of the same m (docs/hil-protocol.md, section 7).
    """

    inputs: tuple[InterfaceVariable, ...]
    outputs: tuple[InterfaceVariable, ...]
    robot: str | None = None

    @classmethod
    def from_variables(
        cls, variables: list[InterfaceVariable], robot: str | None = None
    ) -> Interface:
        """Split ``variables`` (in value-reference order) into inputs and outputs."""
        if robot is not None and (len(robot.split(" ")) != 2 or "\n" in robot):
            raise ValueError(f"robot must be 'SHA256 NAME' without other spaces, got {robot!r}")
        return cls(
            tuple(v for v in variables if v.causality == "input"),
            tuple(v for v in variables if v.causality == "output"),
            robot,
        )

    @property
    def text(self) -> str:
        """The canonical interface text: a header line, ``robot SHA256 NAME`` if the FMU was
        built for another robot than the Mini, one line per variable, LF-terminated."""
        lines = [INTERFACE_HEADER_LINE]
        if self.robot is not None:
            lines.append(f"{ROBOT_LINE} {self.robot}")
        lines += [v.line() for v in self.inputs + self.outputs]
        return "\n".join(lines) + "\n"

    @property
    def hash(self) -> bytes:
        """SHA-256 of the UTF-8 interface text (32 bytes)."""
        return hashlib.sha256(self.text.encode("utf-8")).digest()

    @property
    def n_inputs(self) -> int:
        """Number of float64 values in a STEP request."""
        return len(self.inputs)

    @property
    def n_outputs(self) -> int:
        """Number of float64 values in a REPLY (and in WELCOME)."""
        return len(self.outputs)

    @staticmethod
    def from_text(text: str) -> Interface:
        """Parse a canonical interface text (raises ProtocolError MALFORMED)."""
        lines = text.split("\n")
        if not lines or lines[0] != INTERFACE_HEADER_LINE or lines[-1] != "":
            raise ProtocolError(ErrorCode.MALFORMED, "interface text has no valid header line")
        variables = []
        body = lines[1:-1]
        robot = None
        if body and body[0].startswith(ROBOT_LINE + " "):
            robot = body[0][len(ROBOT_LINE) + 1 :]
            if len(robot.split(" ")) != 2:
                raise ProtocolError(ErrorCode.MALFORMED, f"bad robot line {body[0]!r}")
            body = body[1:]
        for line in body:
            parts = line.split(" ")
            if len(parts) != 4 or parts[0] not in ("input", "output"):
                raise ProtocolError(ErrorCode.MALFORMED, f"bad interface line {line!r}")
            if parts[1] not in ("Real", "Integer", "Boolean"):
                raise ProtocolError(ErrorCode.MALFORMED, f"bad type in interface line {line!r}")
            unit = None if parts[3] == "-" else parts[3]
            variables.append(InterfaceVariable(parts[0], parts[1], parts[2], unit))
        return Interface.from_variables(variables, robot)


def interface_difference(mine: Interface, theirs_text: str) -> str:
    """A short human description of how ``theirs_text`` differs from ``mine`` (for errors)."""
    a = mine.text.split("\n")
    b = theirs_text.split("\n")
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"line {i + 1}: peer has {x!r}, master has {y!r}"
    if len(a) != len(b):
        return f"peer has {len(a) - 2} variables, master has {len(b) - 2}"
    return "texts are equal (hash computed differently?)"


# --- frames --------------------------------------------------------------------------------------


def encode_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    """Header plus payload."""
    return HEADER.pack(MAGIC, VERSION, msg_type, 0, seq & 0xFFFFFFFF, len(payload)) + payload


def decode_header(data: bytes | bytearray | memoryview) -> tuple[int, int, int]:
    """Check magic, version and type of a 16-byte header; return ``(type, seq, length)``.

    The length is not checked here (the receiver knows the limit for each type).
    """
    magic, version, msg_type, _flags, seq, length = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise ProtocolError(
            ErrorCode.BAD_MAGIC, f"bad magic {bytes(magic)!r}, expected {MAGIC!r}", seq
        )
    if version != VERSION:
        raise ProtocolError(
            ErrorCode.BAD_VERSION,
            f"protocol version {version} not supported (this side speaks version {VERSION})",
            seq,
        )
    if msg_type not in MESSAGE_NAMES:
        raise ProtocolError(ErrorCode.BAD_TYPE, f"unknown message type {msg_type}", seq)
    return msg_type, seq, length


# --- payload helpers -----------------------------------------------------------------------------


class _Cursor:
    """Bounds-checked little-endian reads from a payload."""

    def __init__(self, data: bytes, what: str) -> None:
        self.data = data
        self.pos = 0
        self.what = what

    def take(self, fmt: str) -> tuple[Any, ...]:
        s = struct.Struct("<" + fmt)
        if self.pos + s.size > len(self.data):
            raise ProtocolError(
                ErrorCode.MALFORMED,
                f"{self.what} payload truncated at byte {self.pos} ({len(self.data)} bytes)",
            )
        values = s.unpack_from(self.data, self.pos)
        self.pos += s.size
        return values

    def text(self, length_fmt: str, limit: int, label: str) -> str:
        (n,) = self.take(length_fmt)
        if n > limit or self.pos + n > len(self.data):
            raise ProtocolError(
                ErrorCode.MALFORMED, f"{self.what}: {label} of {n} bytes does not fit"
            )
        raw = self.data[self.pos : self.pos + n]
        self.pos += n
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError(ErrorCode.MALFORMED, f"{self.what}: {label} is not UTF-8") from None

    def end(self) -> None:
        if self.pos != len(self.data):
            raise ProtocolError(
                ErrorCode.MALFORMED,
                f"{self.what} payload has {len(self.data) - self.pos} trailing bytes",
            )


def _utf8(text: str, length_fmt: str, limit: int, label: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > limit:
        raise ValueError(f"{label} is {len(raw)} bytes, more than {limit}")
    return struct.pack("<" + length_fmt, len(raw)) + raw


@dataclass(frozen=True)
class Setting:
    """A parameter or start value forwarded in HELLO: variable name, kind name, value."""

    name: str
    kind: str  # "Real", "Integer", "Boolean", "String"
    value: float | int | bool | str


@dataclass
class Hello:
    """The HELLO message (master -> peer)."""

    interface_hash: bytes
    mode: int
    timeout_ms: int
    max_misses: int
    start_time: float
    stop_time: float | None
    n_inputs: int
    n_outputs: int
    interface_text: str
    settings: list[Setting] = field(default_factory=list)


_HELLO_FIXED = struct.Struct("<32sB3xIIddII")


def encode_hello(h: Hello) -> bytes:
    """HELLO payload (see the protocol document, section HELLO)."""
    if len(h.interface_hash) != 32:
        raise ValueError("interface hash must be 32 bytes (SHA-256)")
    stop = math.nan if h.stop_time is None else float(h.stop_time)
    parts = [
        _HELLO_FIXED.pack(
            h.interface_hash,
            h.mode,
            h.timeout_ms,
            h.max_misses,
            float(h.start_time),
            stop,
            h.n_inputs,
            h.n_outputs,
        ),
        _utf8(h.interface_text, "I", MAX_HELLO_PAYLOAD // 2, "interface text"),
        struct.pack("<I", len(h.settings)),
    ]
    for s in h.settings:
        parts.append(_utf8(s.name, "H", MAX_NAME_BYTES, "setting name"))
        kind = KINDS.get(s.kind)
        if kind is None:
            raise ValueError(f"setting {s.name}: unknown kind {s.kind!r}")
        parts.append(struct.pack("<B", kind))
        if kind == KIND_REAL:
            parts.append(struct.pack("<d", float(s.value)))
        elif kind == KIND_INTEGER:
            parts.append(struct.pack("<i", int(s.value)))
        elif kind == KIND_BOOLEAN:
            parts.append(struct.pack("<B", 1 if s.value else 0))
        else:
            parts.append(_utf8(str(s.value), "I", MAX_STRING_BYTES, f"value of {s.name}"))
    payload = b"".join(parts)
    if len(payload) > MAX_HELLO_PAYLOAD:
        raise ValueError(f"HELLO payload of {len(payload)} bytes exceeds {MAX_HELLO_PAYLOAD}")
    return payload


def decode_hello(payload: bytes) -> Hello:
    """Parse a HELLO payload; raises ProtocolError MALFORMED on any inconsistency."""
    c = _Cursor(payload, "HELLO")
    digest, mode, timeout_ms, max_misses, start, stop, n_in, n_out = c.take("32sB3xIIddII")
    if mode not in (MODE_LOCKSTEP, MODE_REALTIME):
        raise ProtocolError(ErrorCode.MALFORMED, f"HELLO: unknown mode {mode}")
    text = c.text("I", MAX_HELLO_PAYLOAD, "interface text")
    (n_settings,) = c.take("I")
    if n_settings > MAX_HELLO_PAYLOAD // 4:
        raise ProtocolError(ErrorCode.MALFORMED, f"HELLO: {n_settings} settings do not fit")
    settings = []
    for _ in range(n_settings):
        name = c.text("H", MAX_NAME_BYTES, "setting name")
        (kind,) = c.take("B")
        if kind == KIND_REAL:
            (value,) = c.take("d")
        elif kind == KIND_INTEGER:
            (value,) = c.take("i")
        elif kind == KIND_BOOLEAN:
            (raw,) = c.take("B")
            if raw > 1:
                raise ProtocolError(ErrorCode.MALFORMED, f"HELLO: Boolean {name} = {raw}")
            value = bool(raw)
        elif kind == KIND_STRING:
            value = c.text("I", MAX_STRING_BYTES, f"value of {name}")
        else:
            raise ProtocolError(ErrorCode.MALFORMED, f"HELLO: setting {name!r} has kind {kind}")
        settings.append(Setting(name, KIND_NAMES[kind], value))
    c.end()
    return Hello(
        digest,
        mode,
        timeout_ms,
        max_misses,
        start,
        None if math.isnan(stop) else stop,
        n_in,
        n_out,
        text,
        settings,
    )


_WELCOME_FIXED = struct.Struct("<32sII")


def encode_welcome(interface_hash: bytes, inputs: list[float], outputs: list[float]) -> bytes:
    """WELCOME payload: the peer's interface hash, its input values and its outputs after
    initialization (the socket FMU adopts both)."""
    return _WELCOME_FIXED.pack(interface_hash, len(inputs), len(outputs)) + struct.pack(
        f"<{len(inputs) + len(outputs)}d", *inputs, *outputs
    )


def welcome_payload_size(n_inputs: int, n_outputs: int) -> int:
    """Length of a WELCOME payload for an interface of this size."""
    return _WELCOME_FIXED.size + 8 * (n_inputs + n_outputs)


def decode_welcome(
    payload: bytes, n_inputs: int, n_outputs: int
) -> tuple[bytes, list[float], list[float]]:
    """Parse WELCOME into ``(hash, inputs, outputs)``; the counts must match the interface."""
    c = _Cursor(payload, "WELCOME")
    digest, n_in, n_out = c.take("32sII")
    if (n_in, n_out) != (n_inputs, n_outputs):
        raise ProtocolError(
            ErrorCode.INTERFACE_MISMATCH,
            f"WELCOME has {n_in} inputs and {n_out} outputs, the interface {n_inputs} and "
            f"{n_outputs}",
        )
    values = list(c.take(f"{n_in + n_out}d"))
    c.end()
    return digest, values[:n_in], values[n_in:]


def encode_error(code: int, message: str) -> bytes:
    """ERROR payload: code, reserved, UTF-8 message (truncated to 4096 bytes)."""
    raw = message.encode("utf-8")[:4096]
    raw = raw.decode("utf-8", "ignore").encode("utf-8")
    return struct.pack("<HHI", code, 0, len(raw)) + raw


def decode_error(payload: bytes) -> tuple[int, str]:
    """Parse ERROR into ``(code, message)``; a malformed ERROR still yields some text."""
    if len(payload) < 8:
        return ErrorCode.MALFORMED, f"malformed ERROR message ({len(payload)} bytes)"
    code, _, n = struct.unpack_from("<HHI", payload, 0)
    return code, payload[8 : 8 + n].decode("utf-8", "replace")


class StepCodec:
    """Preallocated encoders/decoders of STEP and REPLY frames for one interface.

    STEP payload: ``time`` f64, ``step_size`` f64, then ``n_inputs`` f64.
    REPLY payload: ``time`` f64 (the request's time, echoed), then ``n_outputs`` f64.
    """

    def __init__(self, n_inputs: int, n_outputs: int) -> None:
        self.n_inputs = n_inputs
        self.n_outputs = n_outputs
        self.step_payload = 16 + 8 * n_inputs
        self.reply_payload = 8 + 8 * n_outputs
        self._step = struct.Struct(f"<4sBBHIIdd{n_inputs}d")
        self._reply = struct.Struct(f"<4sBBHIId{n_outputs}d")
        self._step_values = struct.Struct(f"<dd{n_inputs}d")
        self._reply_values = struct.Struct(f"<d{n_outputs}d")

    def step_frame(self, seq: int, t: float, h: float, inputs: list[float]) -> bytes:
        """A complete STEP frame."""
        return self._step.pack(MAGIC, VERSION, STEP, 0, seq, self.step_payload, t, h, *inputs)

    def reply_frame(self, seq: int, t: float, outputs: Any) -> bytes:
        """A complete REPLY frame."""
        return self._reply.pack(MAGIC, VERSION, REPLY, 0, seq, self.reply_payload, t, *outputs)

    def decode_step(self, payload: bytes) -> tuple[float, float, tuple[float, ...]]:
        """``(time, step_size, inputs)`` of a STEP payload of the right length."""
        values = self._step_values.unpack(payload)
        return values[0], values[1], values[2:]

    def decode_reply(self, payload: bytes) -> tuple[float, tuple[float, ...]]:
        """``(time, outputs)`` of a REPLY payload of the right length."""
        values = self._reply_values.unpack(payload)
        return values[0], values[1:]


# --- reading frames from a stream ----------------------------------------------------------------


class FrameReader:
    """Reads whole frames from a TCP socket, keeping partial frames across timeouts.

    ``limits`` maps each message type this side accepts to its maximum payload length; a frame of
    another type is refused with BAD_TYPE, a longer one with BAD_LENGTH before its payload is read
    (so a hostile length never makes the reader allocate or wait for it). ``exact`` types must
    have exactly the limit as length.
    """

    def __init__(self, sock: socket.socket, limits: dict[int, int], exact: set[int] | None = None):
        self.sock = sock
        self.limits = dict(limits)
        self.exact = set(exact or ())
        self.buf = bytearray()

    def set_limit(self, msg_type: int, limit: int, exact: bool = False) -> None:
        """Accept ``msg_type`` with payloads up to (or, ``exact``, of exactly) ``limit`` bytes."""
        self.limits[msg_type] = limit
        if exact:
            self.exact.add(msg_type)
        else:
            self.exact.discard(msg_type)

    def _check_header(self) -> tuple[int, int, int]:
        msg_type, seq, length = decode_header(self.buf)
        if msg_type not in self.limits:
            raise ProtocolError(
                ErrorCode.BAD_TYPE,
                f"unexpected message {MESSAGE_NAMES[msg_type]} (type {msg_type}) here",
                seq,
            )
        limit = self.limits[msg_type]
        if length > limit or (msg_type in self.exact and length != limit):
            need = f"exactly {limit}" if msg_type in self.exact else f"at most {limit}"
            raise ProtocolError(
                ErrorCode.BAD_LENGTH,
                f"{MESSAGE_NAMES[msg_type]} frame with a {length}-byte payload refused: the "
                f"interface allows {need} bytes",
                seq,
            )
        return msg_type, seq, length

    def read(self, timeout: float | None) -> Frame | None:
        """The next frame, or None if none is complete within ``timeout`` seconds.

        ``timeout`` None waits forever. Raises ConnectionError when the peer closes the
        connection (also mid-frame) and ProtocolError for an invalid header.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if len(self.buf) >= HEADER.size:
                msg_type, seq, length = self._check_header()
                total = HEADER.size + length
                if len(self.buf) >= total:
                    payload = bytes(self.buf[HEADER.size : total])
                    del self.buf[:total]
                    return Frame(msg_type, seq, payload)
            if deadline is None:
                self.sock.settimeout(None)
            else:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self.sock.settimeout(remaining)
            try:
                chunk = self.sock.recv(65536)
            except TimeoutError:
                return None
            if not chunk:
                where = f" in the middle of a frame ({len(self.buf)} bytes)" if self.buf else ""
                raise ConnectionError(f"connection closed by the other side{where}")
            self.buf += chunk
