"""Real-time mode: paced steps, per-step deadline, hold-last-outputs policy, max_misses."""

from __future__ import annotations

from sims.hil.interface import fmu_interface


def test_late_and_lost_replies_are_counted_outputs_held_then_the_run_ends(
    hil_fmus, drive, fake_peer
):
    iface = fmu_interface(hil_fmus["HilProbe"])

    def behaviour(seq, t, x):
        out = [float(seq), seq, 1.0]
        if seq == 3 or seq >= 8:
            return ("drop",)
        if seq == 4:
            return ("delay", 0.4, out)  # arrives long after its deadline: must be discarded
        return ("reply", out)

    peer = fake_peer(iface, behaviour, [0.0, 0, 0.0])
    probe = drive(hil_fmus["HilProbeSocket"])
    assert probe.init(port=peer.port, mode="realtime", timeout_ms=200, max_misses=3)
    h = 0.01
    seen = []
    for k in range(9):
        assert probe.step_ok(k * h, h), probe.errors()
        seen.append((probe.get("y"), probe.get("count"), probe.get("hil_misses")))
    assert seen == [
        (1.0, 1, 0),
        (2.0, 2, 0),
        (2.0, 2, 1),  # step 3 lost: outputs held, miss counted
        (2.0, 2, 2),  # step 4 late: held (second miss in a row, max_misses 3: go on)
        (5.0, 5, 2),  # in time again: the late reply to step 4 was not applied
        (6.0, 6, 2),
        (7.0, 7, 2),
        (7.0, 7, 3),
        (7.0, 7, 4),
    ]
    assert not probe.step_ok(9 * h, h)  # the third consecutive miss ends the run
    assert any(
        "3 consecutive missed deadlines (max_misses = 3, timeout_ms = 200)" in m
        for m in probe.errors()
    )
    warnings = [m for s, m in probe.messages if s == 1]
    assert any("missed deadline of step 3" in m and "holding the last" in m for m in warnings)


def test_paced_run_against_a_realtime_server_reports_its_misses(hil_fmus, hil_server, drive):
    server = hil_server(hil_fmus["HilProbe"], mode="realtime")
    probe = drive(hil_fmus["HilProbeSocket"])
    # a generous deadline: this checks pacing and the report, not the machine's latency
    assert probe.init(port=server.port, mode="realtime", timeout_ms=2000, u=1.0)
    h = 0.001
    for k in range(200):
        assert probe.step_ok(k * h, h)
    assert probe.get("count") == 200 and probe.get("hil_misses") == 0
    probe.fmu.terminate()
    assert any(
        "real-time HIL: 200 steps, 0 missed deadlines (2000 ms)" in m for _, m in probe.messages
    )
    assert probe.errors() == []


def test_mode_mismatch_is_refused(hil_fmus, hil_server, drive):
    server = hil_server(hil_fmus["HilProbe"], mode="realtime")
    probe = drive(hil_fmus["HilProbeSocket"])
    assert probe.init_fails(port=server.port, timeout_ms=5000)  # lockstep
    assert any(
        "MODE_MISMATCH: this peer serves realtime mode, HELLO asks lockstep" in m
        for m in probe.errors()
    )
    assert server.alive()
