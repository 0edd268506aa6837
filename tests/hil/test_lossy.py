"""The lossy mode of the HIL server and the socket FMU's handling of lost, late and repeated
frames (issue 22): the server drops and delays REPLY frames reproducibly from its seed, the
model still steps every time, and the socket FMU (``reply_timeout_ms`` > 0) holds the last
outputs, reports ``f_valid`` false and counts ``frames_lost`` instead of hanging or failing."""

from __future__ import annotations

import itertools
import threading
from pathlib import Path

import pytest

from sims.hil.interface import fmu_interface
from sims.hil.server import HilServer, LossyOptions, loss_plan

PROJECT_ROOT = Path(__file__).resolve().parents[2]
H = 0.01


@pytest.fixture(scope="module")
def probe_fmus(tmp_path_factory) -> dict[str, Path]:
    """HilProbe.fmu (y = gain u + offset + k, count = steps done) and its socket FMU only."""
    from sims.cosim.build import FmuSpec, build_fmu
    from sims.hil.build import build_socket_fmu

    out = tmp_path_factory.mktemp("lossy_fmus")
    probe = build_fmu(
        FmuSpec("tests/hil/hil_probe_slave.py", ("fmu_common",)), out, root=PROJECT_ROOT
    )
    return {"HilProbe": probe, "HilProbeSocket": build_socket_fmu(probe, out)}


@pytest.fixture
def lossy_server(probe_fmus):
    """Factory: an in-process HilServer for HilProbe with lossy options, serving in a thread."""
    servers: list[tuple[HilServer, threading.Thread]] = []

    def start(**options) -> HilServer:
        server = HilServer(probe_fmus["HilProbe"], **options)
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        servers.append((server, thread))
        return server

    yield start
    for server, thread in servers:
        server.close()
        thread.join(timeout=10.0)


def _run(drive, fmu: Path, port: int, n: int, reply_timeout_ms: int) -> list[tuple]:
    """n steps with u = 0.01 k; per step (f_valid, frames_lost, y, count)."""
    sock = drive(fmu)
    assert sock.init(port=port, timeout_ms=5000, reply_timeout_ms=reply_timeout_ms)
    assert sock.get("f_valid") is True and sock.get("frames_lost") == 0
    rows = []
    for k in range(n):
        sock.set(u=0.01 * (k + 1))
        assert sock.step_ok(k * H, H), sock.errors()
        rows.append(
            (sock.get("f_valid"), sock.get("frames_lost"), sock.get("y"), sock.get("count"))
        )
    sock.fmu.terminate()
    assert sock.errors() == []
    return rows


def test_loss_plan_is_reproducible_from_its_seed():
    options = LossyOptions(drop_rate=0.1, delay_rate=0.2, delay_s=0.01, seed=42)
    a = list(itertools.islice(loss_plan(options), 2000))
    b = list(itertools.islice(loss_plan(options), 2000))
    c = list(itertools.islice(loss_plan(LossyOptions(0.1, 0.2, 0.01, seed=43)), 2000))
    assert a == b and a != c
    assert 150 < a.count("drop") < 250  # 10 % of 2000
    assert 0.15 * 1800 < a.count("delay") < 0.25 * 1800  # 20 % of the rest
    off = list(itertools.islice(loss_plan(LossyOptions()), 100))
    assert off == ["send"] * 100


@pytest.mark.parametrize(
    ("options", "text"),
    [
        ({"drop_rate": 1.5}, "drop_rate must be a probability in [0, 1], got 1.5"),
        ({"delay_rate": -0.1}, "delay_rate must be a probability in [0, 1], got -0.1"),
        ({"delay_s": float("nan")}, "delay_s must be a finite number >= 0 s, got nan"),
        ({"seed": -1}, "seed must be an integer >= 0, got -1"),
    ],
)
def test_bad_lossy_options_are_errors_naming_them(probe_fmus, options, text):
    with pytest.raises(ValueError, match=text.replace("[", r"\[").replace("]", r"\]")):
        HilServer(probe_fmus["HilProbe"], **options)


def test_dropped_replies_are_held_and_reported_reproducibly(probe_fmus, lossy_server, drive):
    n = 30
    server = lossy_server(drop_rate=0.3, seed=4)
    plan = list(itertools.islice(loss_plan(server.lossy), n))
    assert 3 <= plan.count("drop") <= 15 and set(plan) == {"drop", "send"}
    runs = [_run(drive, probe_fmus["HilProbeSocket"], server.address[1], n, 50) for _ in range(2)]
    assert runs[0] == runs[1]  # the same seed, the same losses (every session starts the plan)
    rows = runs[0]
    lost = 0
    y_prev = 2.0 * 0.3 + 0.1  # WELCOME's y (u's start value 0.3)
    for k, (valid, frames_lost, y, count) in enumerate(rows):
        if plan[k] == "drop":
            lost += 1
            assert not valid and y == y_prev  # the last outputs held
        else:
            assert valid and count == k + 1  # the model stepped every time, dropped or not
            assert y == pytest.approx(2.0 * 0.01 * (k + 1) + 0.1, abs=1e-12)
        assert frames_lost == lost
        y_prev = y
    assert server.dropped == plan.count("drop")


def test_delayed_replies_within_the_timeout_are_valid(probe_fmus, lossy_server, drive):
    n = 20
    server = lossy_server(delay_rate=0.3, delay_s=0.005, seed=1)
    plan = list(itertools.islice(loss_plan(server.lossy), n))
    assert plan.count("delay") >= 2
    rows = _run(drive, probe_fmus["HilProbeSocket"], server.address[1], n, 2000)
    assert all(valid for valid, *_ in rows) and rows[-1][1] == 0
    assert [count for *_, count in rows] == list(range(1, n + 1))
    assert server.delayed == plan.count("delay")


def test_replies_later_than_the_timeout_are_lost_and_discarded_when_they_come(
    probe_fmus, lossy_server, drive
):
    """delay_s 0.25 s against reply_timeout_ms 100: the delayed step is lost, and the next one
    too (the link is a stream: its reply queues behind the late one, sent at ~0.25 s, after its
    deadline at ~0.2 s); the late replies are discarded as stale, the run goes on."""
    n = 12
    seed = next(
        s
        for s in range(1000)
        if [
            i
            for i, d in enumerate(itertools.islice(loss_plan(LossyOptions(0, 0.15, 0.25, s)), n))
            if d == "delay"
        ]
        == [4]
    )
    server = lossy_server(delay_rate=0.15, delay_s=0.25, seed=seed)
    rows = _run(drive, probe_fmus["HilProbeSocket"], server.address[1], n, 100)
    valid = [v for v, *_ in rows]
    assert valid == [True] * 4 + [False, False] + [True] * 6
    assert rows[-1][1] == 2
    assert rows[5][2] == rows[3][2]  # held over both lost steps
    assert [count for *_, count in rows[6:]] == list(range(7, n + 1))


def test_a_repeated_frame_does_not_count_as_the_reply(probe_fmus, drive, fake_peer):
    """A peer that answers step 3 with step 2's REPLY again (and never with step 3's): step 3 is
    lost (f_valid false, outputs held), step 4 goes on normally."""
    iface = fmu_interface(probe_fmus["HilProbe"])
    from sims.hil import protocol as P

    codec = P.StepCodec(iface.n_inputs, iface.n_outputs)
    times = {}

    def behaviour(seq, t, x):
        times[seq] = t
        if seq == 3:
            return ("raw", codec.reply_frame(2, times[2], [2.0, 2, 1.0]))
        return ("reply", [float(seq), seq, 1.0])

    peer = fake_peer(iface, behaviour, [0.0, 0, 0.0])
    sock = drive(probe_fmus["HilProbeSocket"])
    assert sock.init(port=peer.port, timeout_ms=2000, reply_timeout_ms=100)
    seen = []
    for k in range(5):
        assert sock.step_ok(k * H, H), sock.errors()
        seen.append((sock.get("f_valid"), sock.get("frames_lost"), sock.get("y")))
    assert seen == [(True, 0, 1.0), (True, 0, 2.0), (False, 1, 2.0), (True, 1, 4.0), (True, 1, 5.0)]
    assert sock.errors() == []


def test_without_reply_timeout_lockstep_still_fails_on_a_missing_reply(
    probe_fmus, drive, fake_peer
):
    """reply_timeout_ms = 0 (the default): the lossless lockstep rule of before."""
    iface = fmu_interface(probe_fmus["HilProbe"])
    peer = fake_peer(iface, lambda seq, t, x: ("drop",), [0.5, 0, 1.0])
    sock = drive(probe_fmus["HilProbeSocket"])
    assert sock.init(port=peer.port, timeout_ms=300)
    assert not sock.step_ok(0.0, H)
    assert any("no REPLY to step 1" in m for m in sock.errors())


# --- the link outputs wired by substitute ----------------------------------------------------


@pytest.fixture(scope="module")
def sink_fmu(probe_fmus) -> Path:
    from sims.cosim.build import FmuSpec, build_fmu

    spec = FmuSpec("tests/hil/hil_link_sink_slave.py", ("fmu_common",))
    return build_fmu(spec, probe_fmus["HilProbe"].parent, root=PROJECT_ROOT)


def _system(connections=()):
    from sims.cosim.ssd import ComponentSpec, Connection, SystemSpec

    return SystemSpec(
        "LinkTest",
        [ComponentSpec("Plant", "HilProbe.fmu"), ComponentSpec("Sink", "HilLinkSink.fmu")],
        [Connection(*c) for c in connections],
    )


def test_substitute_connects_the_link_outputs_to_inputs_of_their_name(
    probe_fmus, sink_fmu, lossy_server
):
    """The socket FMU's f_valid and frames_lost drive the inputs of those names (the FCN
    controller's f_valid) unless a connection drives them already; through the master, the sink
    sees the drops of a lossy peer in the steps they happen."""
    from sims.cosim.master import simulate
    from sims.cosim.ssd import Connection
    from sims.hil.substitute import substitute

    fmu_dir = probe_fmus["HilProbe"].parent
    server = lossy_server(drop_rate=0.3, seed=4)
    url = f"socket://127.0.0.1:{server.address[1]}?reply_timeout_ms=50"
    spec, extra = substitute(_system(), "Plant", url, fmu_dir)
    assert spec.connections == [
        Connection(("Plant", "f_valid"), ("Sink", "f_valid")),
        Connection(("Plant", "frames_lost"), ("Sink", "frames_lost")),
    ]
    assert extra["Plant.reply_timeout_ms"] == 50
    taken = _system([(("Plant", "positive"), ("Sink", "f_valid"))])
    spec2, _ = substitute(taken, "Plant", url, fmu_dir)
    assert spec2.connections[1:] == [Connection(("Plant", "frames_lost"), ("Sink", "frames_lost"))]
    n = 20
    res = simulate(spec, fmu_dir, n * H, H, parameters=extra, record=["Sink.seen_lost"])
    plan = list(itertools.islice(loss_plan(server.lossy), n))
    lost = list(itertools.accumulate(int(d == "drop") for d in plan))  # after step k + 1
    # Jacobi: the sink's output at t_k echoes its input set at t_(k-1), the socket's count
    # after its step k - 1
    seen = [int(v) for v in res["Sink.seen_lost"]]
    assert seen == [0, 0, *lost[:-1]] and lost[-1] >= 3
