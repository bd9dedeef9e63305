"""Config is data validated at the edge: every fault names the file and the key."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.config import REPO_CONFIG, ConfigError, load_config


@pytest.fixture()
def cfgdir(tmp_path: Path) -> Path:
    d = tmp_path / "config"
    shutil.copytree(REPO_CONFIG, d)
    return d


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"{old!r} not in {path.name}"
    path.write_text(text.replace(old, new, 1))


def test_shipped_config_is_valid() -> None:
    cfg = load_config(REPO_CONFIG)
    assert len(cfg.machine.links) == 11
    assert [lk.name for lk in cfg.machine.links if lk.type != "fixed"] == [
        "slew", "lift", "tele1", "pitch", "swing", "tele2", "roll", "tilt"]


def test_misspelt_key_names_file_and_key(cfgdir: Path) -> None:
    _edit(cfgdir / "machine.toml", "max_deg = 75.0", "max_degs = 75.0")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    text = str(exc.value)
    assert "machine.toml" in text and "links[1].max_degs" in text and "unknown key" in text


def test_wrong_unit_for_joint_type_is_an_error(cfgdir: Path) -> None:
    _edit(cfgdir / "machine.toml", "min_m = 0.0\nmax_m = 3.0", "min_deg = 0.0\nmax_deg = 3.0")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    assert "tele1" in str(exc.value) and "do not apply" in str(exc.value)


def test_out_of_range_value_reports_value_and_bound(cfgdir: Path) -> None:
    _edit(cfgdir / "machine.toml", "max_deg = 75.0", "max_deg = 750.0")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    assert "links[1].max_deg = 750.0" in str(exc.value) and "360" in str(exc.value)


def test_inverted_limits_are_rejected(cfgdir: Path) -> None:
    _edit(cfgdir / "machine.toml", "min_deg = -20.0\nmax_deg = 75.0", "min_deg = 75.0\nmax_deg = -20.0")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    assert "not below upper limit" in str(exc.value)


def test_a_scan_pose_must_fit_the_boom(cfgdir: Path) -> None:
    """[jobs] scan_poses are checked against machine.toml when the config loads, not after the
    first scan: the count of joint values, and each joint's limits, naming the joint."""
    pose = "scan_poses = [[0.0, 0.25, 2.8, -0.25, 0.0, 1.8, 0.0, 0.0]]"
    _edit(cfgdir / "daemon.toml", pose, "scan_poses = [[0.0, 0.25, 3.8, -0.25, 0.0, 1.8, 0.0, 0.0], [0.0, 0.25]]")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    text = str(exc.value)
    assert "daemon.toml: [jobs] scan_poses[0]: tele1 = 3.8 m is outside its limits [0, 3] m" in text
    assert "scan_poses[1]: needs 8 joint values" in text


def test_toml_syntax_error_names_the_file(cfgdir: Path) -> None:
    (cfgdir / "machine.toml").write_text("name = \n")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    assert "machine.toml: not valid TOML" in str(exc.value)


def test_missing_machine_file_and_unknown_file(cfgdir: Path) -> None:
    (cfgdir / "machine.toml").unlink()
    (cfgdir / "extra.toml").write_text("")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    assert len(exc.value.problems) == 2
    assert "machine.toml: missing" in str(exc.value) and "extra.toml: not a known config file" in str(exc.value)


def test_config_check_cli(cfgdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", "--config", str(cfgdir)]) == 0
    assert "valid" in capsys.readouterr().out
    _edit(cfgdir / "machine.toml", "d_m = 1.60", "d_m = 'tall'")
    assert main(["config", "check", "--config", str(cfgdir)]) == 2
    err = capsys.readouterr().err
    assert "links[0].d_m" in err and "Traceback" not in err


def test_nonexistent_directory(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope")


def test_an_unseen_cell_too_fine_to_count_is_an_error(cfgdir: Path) -> None:
    """A lining cell of 0.1 mm would make billions of cells: refused with the file and the key."""
    _edit(cfgdir / "spray.toml", "unseen_cell_m = 0.1", "unseen_cell_m = 0.0001")
    with pytest.raises(ConfigError) as exc:
        load_config(cfgdir)
    assert "spray.toml" in str(exc.value) and "unseen_cell_m" in str(exc.value)
