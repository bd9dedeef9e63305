"""`shotcrete kin fk|ik` as a user scripts it: JSON lines in, JSON lines out, clear errors."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest

from daemon.cli import main


def run_cli(args: list[str], stdin: str, monkeypatch: pytest.MonkeyPatch,
            capsys: pytest.CaptureFixture[str]) -> tuple[int, list[dict], str]:
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    code = main(args)
    cap = capsys.readouterr()
    return code, [json.loads(line) for line in cap.out.splitlines()], cap.err


def test_fk_prints_pose_per_line(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(["kin", "fk"], "[0,0,0,0,0,0,0,0]\n\n[0.1,0.2,0.3,0.4,0,0,0.5,0.6]\n", monkeypatch, capsys)
    assert code == 0 and len(out) == 2
    assert np.allclose(out[0]["position"], [11.0, 0.0, 2.65])
    assert np.allclose(out[0]["direction"], [1.0, 0.0, 0.0], atol=1e-12)
    assert np.array(out[1]["matrix"]).shape == (4, 4)


def test_fk_bad_lines_are_reported_and_the_rest_still_answered(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    stdin = "[1,2]\n[0,0,0,0,0,0,0,NaN]\n{oops\n[0,0,0,0,0,0,0,\"x\"]\n[0,0,0,0,0,0,0,0]\n"
    code, out, err = run_cli(["kin", "fk"], stdin, monkeypatch, capsys)
    assert code == 1
    assert [o.get("line") for o in out[:4]] == [1, 2, 3, 4]
    assert "8 numbers" in out[0]["error"] and "NaN" in out[1]["error"] and "JSON" in out[2]["error"]
    assert "not a number" in out[3]["error"]
    assert "position" in out[4]
    assert "Traceback" not in err and "line 2:" in err


def test_ik_round_trip_through_fk(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    q = [0.2, 0.6, 1.0, -0.5, 0.0, 0.0, 0.4, 0.8]
    _, fk_out, _ = run_cli(["kin", "fk"], json.dumps(q) + "\n", monkeypatch, capsys)
    pose = fk_out[0]
    lines = "\n".join([
        json.dumps({"matrix": pose["matrix"]}),
        json.dumps({"position": pose["position"], "direction": pose["direction"]}),
        json.dumps({"position": pose["position"], "direction": pose["direction"], "mode": "fixed"}),
    ]) + "\n"
    code, out, _ = run_cli(["kin", "ik"], lines, monkeypatch, capsys)
    assert code == 0
    assert len(out[0]["solutions"]) == 8
    assert np.allclose(out[0]["chosen"], q, atol=1e-9)
    for o in out[1:]:
        _, back, _ = run_cli(["kin", "fk"], json.dumps(o["chosen"]) + "\n", monkeypatch, capsys)
        assert np.allclose(back[0]["position"], pose["position"], atol=1e-8)
        assert np.allclose(back[0]["direction"], pose["direction"], atol=1e-8)


def test_ik_bad_and_unreachable_targets(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    stdin = "\n".join([
        '{"position":[40,0,3],"direction":[1,0,0]}',
        '{"position":[9,0,3]}',
        '{"position":[9,0,3],"direction":[1,0,0],"mode":"magic"}',
        '{"matrix":[[1,0,0,0],[0,1,0,0],[0,0,2,0],[0,0,0,1]]}',
        '{"position":[9,0,3],"direction":[1,0,0],"seed":[1,2,3]}',
    ]) + "\n"
    code, out, err = run_cli(["kin", "ik"], stdin, monkeypatch, capsys)
    assert code == 1
    assert out[0]["chosen"] is None and out[0]["reason"].startswith("out of reach")
    assert "both" in out[1]["error"]
    assert "mode" in out[2]["error"]
    assert "not a rotation" in out[3]["error"]
    assert "seed must have 8 numbers" in out[4]["error"]
    assert "Traceback" not in err


def test_console_script_runs_from_a_shell() -> None:
    exe = [sys.executable, "-m", "daemon.cli", "kin", "fk"]
    res = subprocess.run(exe, input="[0,0,0,0,0,0,0,0]\n", capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and '"position"' in res.stdout


def test_bad_config_dir_is_one_clean_line(tmp_path: object, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["kin", "fk", "--config", "/nonexistent/shotcrete"])
    err = capsys.readouterr().err
    assert code == 2 and "does not exist" in err and "Traceback" not in err


def test_a_command_loads_only_its_own_module_and_the_overview_lists_all() -> None:
    """`kin` starts without open3d, matplotlib or FastAPI (the other commands' imports)."""
    code = ("import sys; from daemon.cli import build_parser; build_parser(['kin', 'fk']); "
            "print([m for m in ('open3d', 'matplotlib', 'fastapi', 'daemon.cli.serve') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    overview = subprocess.run([sys.executable, "-m", "daemon.cli", "--help"], capture_output=True,
                              text=True, check=True).stdout
    for name in ("config", "kin", "sim", "scan", "plan", "thickness", "serve"):
        assert f"    {name}" in overview
