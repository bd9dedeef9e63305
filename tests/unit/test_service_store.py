"""Where the daemon keeps its records, and that they are written whole and read back."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from daemon.config import REPO_CONFIG, Config
from daemon.service.store import Store, StoreError, data_dir


def _with_dir(cfg: Config, directory: Path, data: str = "") -> Config:
    store = cfg.daemon.store.model_copy(update={"data_dir": data})
    return dataclasses.replace(cfg, directory=directory,
                               daemon=cfg.daemon.model_copy(update={"store": store}))


def test_the_data_directory_is_never_inside_the_package(cfg: Config, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("STATE_DIRECTORY", raising=False)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    assert data_dir(_with_dir(cfg, REPO_CONFIG.resolve())) == REPO_CONFIG.parent / "var"
    assert data_dir(_with_dir(cfg, tmp_path / "etc")) == tmp_path / "state" / "shotcrete"
    assert data_dir(_with_dir(cfg, tmp_path / "etc", "records")) == tmp_path / "etc" / "records"
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/shotcrete:/var/lib/other")
    assert data_dir(_with_dir(cfg, tmp_path / "etc")) == Path("/var/lib/shotcrete")
    package = REPO_CONFIG.parent / "daemon"
    assert package not in data_dir(_with_dir(cfg, REPO_CONFIG.resolve())).parents


def test_records_round_trip(tmp_path: Path) -> None:
    store = Store(tmp_path / "var")
    store.write_plan("20260101-000000-001-plan", {"passes": []})
    store.write_report("20260101-000000-002-spray", {"id": "20260101-000000-002-spray", "outcome": "done"})
    store.write_report("20260101-000000-003-spray", {"id": "20260101-000000-003-spray", "outcome": "fault"})
    assert [r["outcome"] for r in store.recent_reports(10)] == ["fault", "done"]
    assert store.read_report("20260101-000000-002-spray") == {"id": "20260101-000000-002-spray",
                                                              "outcome": "done"}
    assert store.read_report("../../etc/passwd") is None
    assert not list((tmp_path / "var").rglob("*.tmp"))  # written whole, then renamed
    store.append_event({"seq": 1})
    store.append_event({"seq": 2})
    assert (tmp_path / "var" / "events.jsonl").read_text().splitlines() == ['{"seq":1}', '{"seq":2}']


def test_the_latch_survives_and_clears(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.save_latch([{"code": "estop", "message": "software E-stop"}])
    assert Store(tmp_path).load_latch() == [{"code": "estop", "message": "software E-stop"}]
    store.save_latch([])
    assert store.load_latch() == []
    (tmp_path / "latch.json").write_text("{not json")
    assert store.load_latch() == []


def test_an_unwritable_data_directory_is_one_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(StoreError, match=r"data directory .*file/var: cannot write there"):
        Store(blocker / "var")
