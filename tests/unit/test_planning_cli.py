"""``shotcrete plan`` and ``shotcrete thickness`` end to end on simulated scans: the files they
write, and one clear line for bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from daemon.cli import main
from daemon.config import REPO_CONFIG, Config
from daemon.kinematics.chain import Chain
from drivers.lidar.files import write_scan
from drivers.lidar.scan import Scan
from drivers.sim.lidar import SimLidar, lidar_poses
from tests.unit.test_planning_scene import world

POSE = [0.0, 0.2, 0.5, -0.2, 0.0, 0.3, 0.0, 0.0]


@pytest.fixture(scope="module")
def setup(cfg: Config, chain: Chain, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A config directory planning a short section, and a simulated scan (LiDAR frame)."""
    d = tmp_path_factory.mktemp("plan")
    conf = d / "config"
    shutil.copytree(REPO_CONFIG, conf)
    text = (conf / "spray.toml").read_text()
    text = text.replace("start_ahead_m = 8.0", "start_ahead_m = 11.0")
    text = text.replace("length_m = 6.0", "length_m = 0.4").replace("point_spacing_m = 0.1",
                                                                     "point_spacing_m = 0.2")
    (conf / "spray.toml").write_text(text)
    w = world(cfg, rough=True)
    lidar = SimLidar(w, cfg.sim.lidar.model_copy(update={"points": 250_000}))
    true_pose, _ = lidar_poses(chain, cfg.machine.lidar_mount, lidar.cfg, np.array(POSE))
    scan = d / "scan.npz"
    write_scan(scan, lidar.scan(true_pose, seed=5))
    return conf, scan


def test_plan_writes_the_plan_its_map_and_a_summary(setup: tuple[Path, Path], tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    conf, scan = setup
    out = tmp_path / "plan.json"
    rc = main(["plan", str(scan), "--pose", json.dumps(POSE), "--config", str(conf), "-o", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert set(doc) == {"axis", "passes", "coverage", "thickness", "transits", "timings_s"}
    assert doc["thickness"]["map"] == "plan.png" and (tmp_path / "plan.png").stat().st_size > 10_000
    pts = doc["passes"][0]["points"]
    assert len(pts) > 50 and all((p["joints"] is None) == (not p["reachable"]) for p in pts)
    assert {"perception", "ik", "deposition", "planning", "total"} <= set(doc["timings_s"])
    summary = json.loads(capsys.readouterr().out)
    assert summary["passes"] == len(doc["passes"]) and 0 < summary["reachable"] <= 1


def test_thickness_measures_the_layer_between_two_scans(setup: tuple[Path, Path], tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """The same scan before and after: no layer, 0 mm everywhere measured."""
    conf, scan = setup
    out = tmp_path / "map.json"
    rc = main(["thickness", str(scan), str(scan), "--pose", json.dumps(POSE), "--config", str(conf),
               "-o", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert abs(doc["stats"]["mean_mm"]) < 1.0 and doc["stats"]["within_tolerance"] == 0.0
    assert (tmp_path / "map.png").is_file()
    assert json.loads(capsys.readouterr().out)["measured"] > 0.9


def test_bad_input_is_one_line_and_a_non_zero_exit(setup: tuple[Path, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    conf, _ = setup
    out = str(tmp_path / "p.json")
    empty = tmp_path / "empty.npz"
    np.savez(empty, x=np.zeros(0), y=np.zeros(0), z=np.zeros(0))
    nan = tmp_path / "nan.npz"
    write_scan(nan, Scan(np.array([[1.0, 2.0, 3.0], [np.nan, 0.0, 0.0]])))
    far = tmp_path / "far.npz"
    write_scan(far, Scan(np.random.default_rng(0).uniform(-0.5, 0.5, (6000, 3))))
    cases = [([str(tmp_path / "missing.ply")], "missing.ply"), ([str(empty)], "no points"),
             ([str(nan)], "NaN"), ([str(far)], str(far))]
    for args, words in cases:
        rc = main(["plan", *args, "--config", str(conf), "-o", out])
        err = capsys.readouterr().err.strip()
        assert rc != 0 and "\n" not in err and words in err and "Traceback" not in err
    rc = main(["plan", str(far), "--config", str(conf), "--deficits", str(empty), "-o", out])
    assert rc != 0 and "not valid JSON" in capsys.readouterr().err
