"""The real daemon in-process against a test copy of config/: a short, coarse spray section over
the crown (a whole job in about half a minute of real time), a lighter simulated scan, records in
a temporary directory, a known token, port 0, and a fake 3D view that records what it is shown.
Clients: httpx over the ASGI transport (REST) and a real uvicorn server on 127.0.0.1 for the
WebSocket."""

from __future__ import annotations

import asyncio
import dataclasses
import re
import shutil
import socket
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from daemon.api.app import create_app
from daemon.api.auth import Auth
from daemon.api.hub import StatusHub
from daemon.config import REPO_CONFIG, Config, load_config
from daemon.kinematics.chain import Chain
from daemon.service.core import Service

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def set_keys(path: Path, values: dict[str, str]) -> None:
    """Replace ``key = …`` lines (the first of each key) in a TOML file."""
    text = path.read_text()
    for key, value in values.items():
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
        assert n == 1, f"{path.name}: no key {key}"
    path.write_text(text)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def daemon_toml(data_dir: Path, port: int = 0, view_port: int = 18081) -> str:
    return f"""backend = "sim"
[api]
host = "127.0.0.1"
port = {port}
token = "{TOKEN}"
status_hz = 10.0
[view]
enabled = true
port = {view_port}
[store]
data_dir = "{data_dir}"
[jobs]
scan_poses = []
"""


def make_config(root: Path, port: int = 0) -> Path:
    conf = root / "config"
    shutil.copytree(REPO_CONFIG, conf)
    (conf / "daemon.toml").write_text(daemon_toml(root / "var", port, free_port()))
    set_keys(conf / "sim.toml", {"points": "150000"})
    # two short arcs over the crown, one pass: a whole job in about half a minute
    set_keys(conf / "spray.toml", {"start_ahead_m": "11.0", "length_m": "0.2", "min_height_m": "7.45",
                                   "thickness_mm": "30.0", "arc_min_height_m": "7.45",
                                   "point_spacing_m": "0.2", "nozzle_speed_m_s": "0.5"})
    return conf


@pytest.fixture(scope="session")
def test_config_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_config(tmp_path_factory.mktemp("daemon"))


@pytest.fixture
def test_cfg(test_config_dir: Path, tmp_path: Path) -> Config:
    """The test config, with its own data directory for each test."""
    cfg = load_config(test_config_dir)
    store = cfg.daemon.store.model_copy(update={"data_dir": str(tmp_path / "var")})
    return dataclasses.replace(cfg, daemon=cfg.daemon.model_copy(update={"store": store}))


class FakeView:
    """Records the SceneView calls (the contract of daemon/notes/daemon.md)."""

    def __init__(self, chain: Chain, host: str, port: int):
        self.chain, self.host, self.port = chain, host, port
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        self.started = self.stopped = False

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> None:
        self.started = True

    def stop(self) -> None:
        self.stopped = True

    def names(self) -> set[str]:
        return {name for name, _ in self.calls}

    def __getattr__(self, name: str) -> Callable[..., None]:
        if name not in ("show_cloud", "show_path", "show_thickness", "update_pose"):
            raise AttributeError(name)

        def record(*args: Any) -> None:
            self.calls.append((name, args))

        return record


class Daemon:
    """A started service with its app, and a REST client on it."""

    def __init__(self, service: Service, app: Any, client: httpx.AsyncClient, hub: StatusHub,
                 views: list[FakeView]):
        self.service, self.app, self.client, self.hub, self.views = service, app, client, hub, views

    async def status(self) -> dict[str, Any]:
        r = await self.client.get("/api/status")
        assert r.status_code == 200
        doc: dict[str, Any] = r.json()
        return doc

    async def wait(self, what: str, ok: Callable[[dict[str, Any]], bool], limit_s: float = 120.0
                   ) -> dict[str, Any]:
        """Poll the status until ``ok``; a guard against hanging, not a timing assertion."""
        s = await self.status()
        for _ in range(int(limit_s / 0.1)):
            if ok(s):
                return s
            await asyncio.sleep(0.1)
            s = await self.status()
        raise AssertionError(f"never got {what}; last status: state {s['state']}, job {s['job']}, "
                             f"faults {s['faults']}")

    async def post(self, path: str, body: Any = None, token: str | None = TOKEN) -> httpx.Response:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return await self.client.post(path, json=body, headers=headers)

    async def scan_and_plan(self) -> dict[str, Any]:
        assert (await self.post("/api/jobs/scan")).status_code == 202
        await self.wait("the scan", lambda s: s["state"] == "idle" and s["scan"] is not None)
        assert (await self.post("/api/jobs/plan", {})).status_code == 202
        return await self.wait("the plan", lambda s: s["state"] == "ready")


@pytest.fixture
async def daemon(test_cfg: Config) -> AsyncIterator[Daemon]:
    views: list[FakeView] = []

    def factory(chain: Chain, host: str, port: int) -> FakeView:
        views.append(FakeView(chain, host, port))
        return views[-1]

    service = Service(test_cfg, view_factory=factory)
    api = test_cfg.daemon.api
    hub = StatusHub(service.status, api.status_hz, api.ws_send_timeout_s, api.ws_max_clients)
    app = create_app(service, Auth(TOKEN, api.ws_ticket_s), hub)
    await service.start()
    hub.start()
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://daemon") as client:
        d = Daemon(service, app, client, hub, views)
        await d.wait("the first joint state", lambda s: len(s["joints"]) == 8)
        yield d
    await service.make_safe("test over")
    await hub.stop()
    await service.stop()


def finite(values: list[Any]) -> bool:
    return bool(np.isfinite(np.array(values, dtype=float)).all())
