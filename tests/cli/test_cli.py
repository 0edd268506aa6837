"""The cdpr-fcn command line: --help everywhere, --json prints exactly one JSON object."""

import json
import zipfile
from pathlib import Path

import pytest

from sims.cli import main


@pytest.mark.parametrize("command", ["workspace", "figure", "bench", "build"])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "usage: cdpr-fcn " + command in capsys.readouterr().out


def test_figure_vector_field(tmp_path, capsys):
    out = tmp_path / "fig4.png"
    assert main(["figure", "vector-field", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result == {"figure": "vector-field", "out": str(out)}
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bench_json(capsys):
    assert main(["bench", "--cycles", "50", "--only", "fcn", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["cycles"] == 50
    assert result["fcn_step_us"] > 0 and result["fcn_step_p99_us"] >= result["fcn_step_us"]
    assert "cores" in result["machine"]


def test_bench_unknown_name_is_an_error(capsys):
    assert main(["bench", "--only", "warp-drive", "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "unknown benchmark" in captured.err


def test_speed_the_physics_caps_is_reported_as_what_ran(built_fmus, capsys):
    from cdpr import POSITIONS
    from trajectory_fmu.profile import DEFAULT_A_MAX, PointToPoint

    fmu_dir = str(built_fmus["CdprPlant"].parent)
    argv = ["run", "trajectory", "--target", "r1", "--speed", "100", "--controller", "ik"]
    assert main([*argv, "--fmu-dir", fmu_dir, "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    x0 = [*POSITIONS["r0"], 0.0, 0.0, 0.0]
    x1 = [*POSITIONS["r1"], 0.0, 0.0, 0.0]
    v_peak = PointToPoint(x0, x1, 100.0, DEFAULT_A_MAX).v_peak
    assert result["speed"] == 100.0  # what was asked
    assert result["speed_peak"] == pytest.approx(v_peak, rel=1e-12) and v_peak < 2.0
    (warning,) = captured.err.splitlines()
    assert warning.startswith("cdpr-fcn run trajectory: warning: --speed 100 m/s is not reached")
    assert f"{v_peak:.4g} m/s (reported as speed_peak)" in warning


def test_build_reports_each_file_and_its_validation(tmp_path, capsys):
    out = tmp_path / "fmus"
    assert main(["build", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    by_kind: dict[str, list] = {}
    for f in result["files"]:
        by_kind.setdefault(f["kind"], []).append(f)
        assert Path(f["file"]).is_file()
    names = {Path(f["file"]).stem for f in by_kind["fmu"]}
    assert {"CdprPlant", "FcnController", "MpcController", "Trajectory"} <= names
    assert all(f["valid"] is True and f["problems"] == [] for f in by_kind["fmu"])
    assert all(f["checks"] == "fmpy validate" for f in by_kind["fmu"])
    assert {Path(f["file"]).name for f in by_kind["interface sheet"]} == {f"{n}.md" for n in names}
    assert all(f["valid"] is None for f in by_kind["interface sheet"])
    (ssp,) = by_kind["ssp"]
    assert ssp["file"] == str(out / "CdprFcn.ssp") and ssp["valid"] is True
    assert result["fmus"] == [f["file"] for f in by_kind["fmu"]]


def test_build_text_names_an_invalid_file_and_exits_2(monkeypatch, capsys):
    import sims.cosim.build as build

    files = [
        build.BuiltFile(Path("a/X.fmu"), "fmu", True, "fmpy validate"),
        build.BuiltFile(Path("a/X.md"), "interface sheet", None, "Markdown, not validated"),
        build.BuiltFile(Path("S.ssp"), "ssp", False, "SSD schema", ("source b.fmu missing",)),
    ]
    monkeypatch.setattr(build, "build_all_files", lambda *args, **kwargs: files)
    assert main(["build", "--out", "unused"]) == 2
    assert capsys.readouterr().out.splitlines() == [
        "wrote a/X.fmu: valid (fmpy validate: no problem)",
        "wrote a/X.md (interface sheet, Markdown, not validated)",
        "wrote S.ssp: INVALID (SSD schema): source b.fmu missing",
    ]


def test_bench_hil_keys(capsys):
    # lockstep over loopback: the socket FMU against `cdpr-fcn hil serve` hosting the plant
    # (hil_rtt_*), against an echo peer (hil_rtt_echo_*), and the plant's step in process
    assert main(["bench", "--cycles", "50", "--only", "hil", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    keys = ["hil_rtt_us", "hil_rtt_p99_us", "hil_rtt_echo_us", "hil_rtt_echo_p99_us"]
    for key in [*keys, "hil_local_step_us"]:
        assert result[key] > 0, key
    assert result["hil_rtt_p99_us"] >= result["hil_rtt_us"]
    assert result["hil_rtt_echo_p99_us"] >= result["hil_rtt_echo_us"]


def test_fmu_dir_rebuilds_a_build_from_other_sources(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A build directory that build_all wrote from other sources (an older checkout) is rebuilt;
    a current one, and one without build_all's stamp, are used as they are."""
    from sims.cli import common
    from sims.cosim import build

    calls: list[Path] = []
    monkeypatch.setattr(build, "build_all", lambda out, robot_file=None: calls.append(out))
    for name in ("Trajectory.fmu", "FcnController.fmu", "CdprPlant.fmu"):
        zipfile.ZipFile(tmp_path / name, "w").close()  # FMUs that bundle no robot: the Mini's
    common.fmu_dir(str(tmp_path))
    assert calls == []  # no stamp: not judged
    (tmp_path / build.FINGERPRINT_FILE).write_text("0" * 64 + "\n")
    common.fmu_dir(str(tmp_path))
    assert calls == [tmp_path]
    assert "built from other sources: rebuilding" in capsys.readouterr().err
    (tmp_path / build.FINGERPRINT_FILE).write_text(build.sources_fingerprint() + "\n")
    common.fmu_dir(str(tmp_path))
    assert calls == [tmp_path]  # current: not rebuilt
