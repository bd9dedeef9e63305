"""Schema of config/daemon.toml: where the daemon listens, how its control loop judges its own
health, how jobs move the boom, where it keeps its records, and the simulated machine it drives
until the CAN backend exists.

Every server binds to loopback unless ``allow_remote`` says otherwise; the 3D view has no
authentication of its own, so it never binds anywhere else.
"""

from __future__ import annotations

import ipaddress
from typing import Literal

from pydantic import Field, field_validator, model_validator

from daemon.schema import StrictModel


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (127.0.0.0/8, ::1 or 'localhost')."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ApiConfig(StrictModel):
    """The REST/WebSocket API and the dashboard it serves."""

    host: str = Field("127.0.0.1", description="address to bind; loopback unless allow_remote")
    port: int = Field(8080, ge=0, le=65535, description="0: any free port (tests)")
    allow_remote: bool = Field(False, description="allow a non-loopback host (cab screen on a LAN)")
    token: str = Field("", description="bearer token for mutating calls; empty: the environment "
                       "variable named by token_env, else a random token for this run")
    token_env: str = Field("SHOTCRETE_API_TOKEN", min_length=1)
    ws_ticket_s: float = Field(60.0, ge=1.0, le=3600.0,
                               description="lifetime of a WebSocket ticket (query-string token)")
    status_hz: float = Field(10.0, gt=0.0, le=10.0, description="WebSocket status updates per second")
    ws_send_timeout_s: float = Field(2.0, gt=0.0, le=60.0,
                                     description="a client that takes longer to take one update is dropped")
    ws_max_clients: int = Field(16, ge=1, le=256)

    @model_validator(mode="after")
    def _loopback(self) -> ApiConfig:
        if not self.allow_remote and not is_loopback(self.host):
            raise ValueError(f"host {self.host!r} is not loopback: set allow_remote = true to "
                             "serve other machines")
        return self


class ViewConfig(StrictModel):
    """The viser 3D view (no authentication: loopback only, no machine controls in it)."""

    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = Field(8081, ge=1, le=65535)
    pose_hz: float = Field(10.0, gt=0.0, le=30.0, description="live pose updates per second")

    @field_validator("host")
    @classmethod
    def _loopback(cls, host: str) -> str:
        if not is_loopback(host):
            raise ValueError(f"host {host!r} is not loopback: the 3D view has no authentication")
        return host


class LoopConfig(StrictModel):
    """The control loop's own safety checks (each trips the one fault latch)."""

    stale_after_s: float = Field(0.05, gt=0.0, le=1.0, description="sensor data older than this")
    max_late_s: float = Field(0.05, gt=0.0, le=1.0,
                              description="a tick this late while the valves are active")
    limit_margin_deg: float = Field(1.0, ge=0.0, le=10.0,
                                    description="a revolute joint this far beyond its limits")
    limit_margin_m: float = Field(0.01, ge=0.0, le=0.2,
                                  description="a prismatic joint this far beyond its limits")
    max_tracking_error_deg: float = Field(5.0, gt=0.0, le=90.0,
                                          description="a revolute joint this far from its reference")
    max_tracking_error_m: float = Field(0.1, gt=0.0, le=2.0,
                                        description="a prismatic joint this far from its reference")
    lateness_window: int = Field(1000, ge=10, le=100_000, description="ticks in the lateness statistics")


class JobsConfig(StrictModel):
    """How the jobs move the boom (the spray job round its plan, the scan job to its further
    scan poses), and the LiDAR mount correction."""

    approach_slowdown: float = Field(
        1.5, ge=1.0, le=10.0,
        description="the move to the plan's start takes this many times the least time the joint limits allow")
    settle_s: float = Field(1.0, ge=0.0, le=30.0, description="closed-loop hold at the start")
    settle_timeout_s: float = Field(
        10.0, gt=0.0, le=120.0, description="the last pass ends after this long settling, settled or not")
    mount_rpy_deg: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="correction of the LiDAR mount's angles (from 'shotcrete scan zero')")
    approach_drift_m: float = Field(
        0.025, gt=0.0, le=0.1, description="a move planned off the control loop's lock (the spray "
        "job's approach, the scan job's moves) starts only if no link has moved farther than this "
        "from where the plan began meanwhile (its first leg then runs next to the checked one)")
    scan_poses: list[list[float]] = Field(
        [[0.0, 0.25, 2.8, -0.25, 0.0, 1.8, 0.0, 0.0]], max_length=4,
        description="further boom poses (joints, rad / m) the scan job moves to and scans from, "
        "merged with the scan where the boom stood (empty: one scan)")


class StoreConfig(StrictModel):
    """Plans, reports and the event log on disk."""

    data_dir: str = Field("", description="empty: $STATE_DIRECTORY (systemd), else var/ beside the "
                          "repository's config, else $XDG_STATE_HOME/shotcrete; relative to the config directory")
    events_kept: int = Field(1000, ge=10, le=100_000, description="events kept in memory for the API")


class SimMachineConfig(StrictModel):
    """The simulated machine the daemon drives (config/sim.toml has its models)."""

    start_joints: list[float] = Field(
        [0.0, 0.2, 0.5, -0.2, 0.0, 0.3, 0.0, 0.0], description="boom pose at start (rad / m)")
    seed: int = Field(0, ge=0, description="sensor noise (and a randomised plant's draw)")
    randomise: bool = Field(False, description="draw the plant from the ranges in sim.toml")
    world_seed: int | None = Field(None, ge=0, description="tunnel seed (default: sim.toml [world] seed)")


class DaemonConfig(StrictModel):
    """``shotcrete serve``: the machine backend, servers, loop checks, jobs, store."""

    backend: Literal["sim"] = Field("sim", description="the machine behind the loop (CAN: a later backend)")
    api: ApiConfig = ApiConfig()
    view: ViewConfig = ViewConfig()
    loop: LoopConfig = LoopConfig()
    jobs: JobsConfig = JobsConfig()
    store: StoreConfig = StoreConfig()
    sim: SimMachineConfig = SimMachineConfig()
