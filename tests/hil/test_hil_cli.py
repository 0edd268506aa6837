"""``cdpr-fcn build-socket`` and ``cdpr-fcn hil serve`` (the server itself: the other tests)."""

from __future__ import annotations

import json
import zipfile

import pytest

from sims.cli import main
from sims.hil.interface import fmu_interface


@pytest.mark.parametrize("argv", [["build-socket"], ["hil", "serve"]])
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    assert "usage: cdpr-fcn " + " ".join(argv) in capsys.readouterr().out


def test_build_socket_json(hil_fmus, tmp_path, capsys):
    assert main(["build-socket", "--like", str(hil_fmus["HilProbe"]), "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    argv = ["build-socket", "--like", str(hil_fmus["HilProbe"]), "--out", str(tmp_path), "--json"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    iface = fmu_interface(hil_fmus["HilProbe"])
    assert result["fmu"] == str(tmp_path / "HilProbeSocket.fmu")
    assert result["interface_hash"] == iface.hash.hex()
    assert result["interface_text"] == iface.text
    assert (result["inputs"], result["outputs"]) == (2, 3)
    with zipfile.ZipFile(result["fmu"]) as z:
        md = z.read("modelDescription.xml").decode()
    for name in ("gain", "u", "y", "host", "port", "mode", "timeout_ms", "max_misses"):
        assert f'name="{name}"' in md
    assert 'name="y"' in md and 'unit="m"' in md


def test_build_socket_refuses_a_missing_fmu(tmp_path, capsys):
    assert main(["build-socket", "--like", str(tmp_path / "nope.fmu"), "--out", str(tmp_path)]) == 2
    assert "no FMU" in capsys.readouterr().err


def test_serve_refuses_a_missing_fmu(tmp_path, capsys):
    assert main(["hil", "serve", "--fmu", str(tmp_path / "nope.fmu"), "--port", "0"]) == 2
    assert "no FMU" in capsys.readouterr().err


@pytest.mark.parametrize("model", ["FcnController", "Trajectory", "HilProbe"])
def test_socket_fmu_mirrors_the_variables(hil_fmus, model):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    def variables(path):
        md = read_model_description(str(path))
        return {
            v.name: (v.type, v.causality, v.variability, v.unit, v.start)
            for v in md.modelVariables
            if v.causality in ("parameter", "input", "output")
        }

    like = variables(hil_fmus[model])
    mirror = variables(hil_fmus[f"{model}Socket"])
    extras = {"host", "port", "mode", "timeout_ms", "max_misses", "hil_misses"}
    # issue 22: the link outputs, unless the mirrored FMU has a variable of that name (the FCN
    # controller's input f_valid), and reply_timeout_ms
    extras |= {"f_valid", "frames_lost", "reply_timeout_ms"} - set(like)
    assert set(mirror) == set(like) | extras
    assert {k: mirror[k] for k in like} == like
    assert validate_fmu(str(hil_fmus[f"{model}Socket"])) == []
