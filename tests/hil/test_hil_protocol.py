"""The CDPR-HIL codec: layouts as documented, round trips, and refusals of malformed input."""

from __future__ import annotations

import math
import socket
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sims.hil import protocol as P

IFACE = P.Interface.from_variables(
    [
        P.InterfaceVariable("input", "Real", "u", None),
        P.InterfaceVariable("output", "Real", "y", "m"),
    ]
)


def test_interface_text_and_hash_are_canonical():
    assert IFACE.text == "cdpr-hil-interface 1\ninput Real u -\noutput Real y m\n"
    import hashlib

    assert IFACE.hash == hashlib.sha256(IFACE.text.encode()).digest()
    assert P.Interface.from_text(IFACE.text) == IFACE


def test_documented_session_bytes():
    """The byte-level example of docs/hil-protocol.md, section 9."""
    codec = P.StepCodec(1, 1)
    step = codec.step_frame(1, 0.0, 0.001, [1.0])
    assert step.hex(" ") == (
        "43 48 49 4c 01 03 00 00 01 00 00 00 18 00 00 00 "
        "00 00 00 00 00 00 00 00 fc a9 f1 d2 4d 62 50 3f 00 00 00 00 00 00 f0 3f"
    )
    reply = codec.reply_frame(1, 0.0, [2.5])
    assert reply[:16].hex(" ") == "43 48 49 4c 01 04 00 00 01 00 00 00 10 00 00 00"
    assert P.encode_frame(P.BYE, 2).hex(" ") == "43 48 49 4c 01 06 00 00 02 00 00 00 00 00 00 00"
    welcome = P.encode_frame(P.WELCOME, 0, P.encode_welcome(IFACE.hash, [0.0], [0.0]))
    assert struct.unpack_from("<I", welcome, 12)[0] == 56 == P.welcome_payload_size(1, 1)


def test_hello_layout_and_round_trip():
    hello = P.Hello(
        IFACE.hash,
        P.MODE_REALTIME,
        3,
        7,
        0.5,
        None,
        1,
        1,
        IFACE.text,
        [
            P.Setting("K_p", "Real", 0.206),
            P.Setting("n", "Integer", -3),
            P.Setting("on", "Boolean", True),
            P.Setting("robot_file", "String", "röbot.toml"),
        ],
    )
    payload = P.encode_hello(hello)
    assert payload[:32] == IFACE.hash
    assert struct.unpack_from("<B3xIIddIII", payload, 32)[:3] == (1, 3, 7)
    assert math.isnan(struct.unpack_from("<d", payload, 52)[0])
    assert struct.unpack_from("<I", payload, 68)[0] == len(IFACE.text)
    back = P.decode_hello(payload)
    assert back == hello


def test_decoding_refuses_trailing_and_truncated_payloads():
    hello = P.Hello(IFACE.hash, 0, 1, 1, 0.0, 1.0, 1, 1, IFACE.text, [])
    payload = P.encode_hello(hello)
    with pytest.raises(P.ProtocolError, match="trailing bytes"):
        P.decode_hello(payload + b"\0")
    with pytest.raises(P.ProtocolError, match="truncated"):
        P.decode_hello(payload[:40])
    with pytest.raises(P.ProtocolError, match="WELCOME has 2 inputs"):
        P.decode_welcome(P.encode_welcome(IFACE.hash, [0.0, 1.0], [0.0]), 1, 1)


def test_header_checks():
    with pytest.raises(P.ProtocolError) as info:
        P.decode_header(b"XXXX" + bytes(12))
    assert info.value.code == P.ErrorCode.BAD_MAGIC
    with pytest.raises(P.ProtocolError) as info:
        P.decode_header(struct.pack("<4sBBHII", P.MAGIC, 2, 1, 0, 0, 0))
    assert info.value.code == P.ErrorCode.BAD_VERSION
    assert "version 2 not supported" in str(info.value)


def test_reader_refuses_an_oversized_frame_before_its_payload():
    a, b = socket.socketpair()
    with a, b:
        reader = P.FrameReader(b, {P.REPLY: 16}, exact={P.REPLY})
        a.sendall(struct.pack("<4sBBHII", P.MAGIC, 1, P.REPLY, 0, 1, 1 << 30))
        with pytest.raises(P.ProtocolError) as info:
            reader.read(5.0)
        assert info.value.code == P.ErrorCode.BAD_LENGTH


def test_reader_keeps_partial_frames_across_timeouts_and_reports_eof():
    a, b = socket.socketpair()
    with a, b:
        codec = P.StepCodec(1, 1)
        reader = P.FrameReader(b, {P.REPLY: codec.reply_payload}, exact={P.REPLY})
        frame = codec.reply_frame(4, 0.25, [1.5])
        a.sendall(frame[:10])
        assert reader.read(0.01) is None
        a.sendall(frame[10:] + frame[:3])
        got = reader.read(1.0)
        assert (got.type, got.seq, codec.decode_reply(got.payload)) == (P.REPLY, 4, (0.25, (1.5,)))
        a.close()
        with pytest.raises(ConnectionError, match="middle of a frame"):
            reader.read(1.0)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_fuzzed_payloads_only_raise_protocol_errors(data):
    for decode in (P.decode_hello, lambda d: P.decode_welcome(d, 1, 2)):
        try:
            decode(data)
        except P.ProtocolError:
            pass
    P.decode_error(data)  # never raises
    try:
        P.Interface.from_text(data.decode("utf-8", "replace"))
    except P.ProtocolError:
        pass


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=120))
def test_fuzzed_streams_never_hang_the_reader(data):
    a, b = socket.socketpair()
    with a, b:
        reader = P.FrameReader(b, {P.HELLO: 64, P.ERROR: 64})
        a.sendall(data)
        a.close()
        for _ in range(10):
            try:
                if reader.read(1.0) is None:
                    break
            except (P.ProtocolError, ConnectionError):
                break
