"""The API's data: one pydantic model per request body and response (the OpenAPI schema follows
from them). Request bodies reject unknown fields, so a misspelt key is a 422, not a silent
default. Joint values are shown in degrees (revolute) or metres (prismatic), as ``unit`` says."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

# job, plan and report ids: 20261213-131643-001-plan
ID_PATTERN = r"^[0-9]{8}-[0-9]{6}-[0-9]{3,}-(scan|plan|spray)$"


class Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PlanRequest(Body):
    """Overrides of config/spray.toml [target] for this plan (same keys, units and bounds)."""

    start_ahead_m: float | None = Field(None, description="the section starts this far ahead of the boom")
    length_m: float | None = Field(None, description="length of the section")
    min_height_m: float | None = Field(None, description="lining above this height over the floor")
    thickness_mm: float | None = Field(None, description="layer to build")

    def overrides(self) -> dict[str, float]:
        return {k: v for k, v in self.model_dump().items() if v is not None}


class SprayRequest(Body):
    plan_id: str | None = Field(None, pattern=ID_PATTERN,
                                description="refuse unless this is the loaded plan")


class EstopRequest(Body):
    source: str = Field("api", min_length=1, max_length=64, description="who pressed it")


class JobAccepted(BaseModel):
    id: str
    kind: str
    state: str


class CommandResult(BaseModel):
    state: str
    message: str


class Ticket(BaseModel):
    ticket: str
    expires_in_s: float


class JointStatus(BaseModel):
    name: str
    unit: str
    measured: float
    planned: float | None
    error: float | None


class NozzleStatus(BaseModel):
    position_error_mm: float | None
    angle_error_deg: float | None


class FaultStatus(BaseModel):
    code: str
    message: str


class LoopStatus(BaseModel):
    ticks: int
    missed: int
    period_ms: float
    late_p50_ms: float
    late_p99_ms: float
    late_max_ms: float
    late_worst_ms: float
    healthy: bool


class JobStatus(BaseModel):
    """A running job; spray jobs add the segment (approach, settle, pass k/n) and the times."""

    id: str
    kind: str
    started: float | None
    phase: str
    fraction: float
    plan_id: str | None = None
    executor: str | None = None
    spraying: bool | None = Field(None, description="spray jobs: whether the spray is on now (inside a "
                                  "pass's spray window, the path running)")
    elapsed_s: float | None = None
    remaining_s: float | None = None
    segment: int | None = None
    segments: int | None = None


class ScanRef(BaseModel):
    id: str
    points: int
    time: float


class PlanRef(BaseModel):
    id: str
    loaded: bool


class EventsRef(BaseModel):
    last: int


class Status(BaseModel):
    state: str
    backend: str
    valves: str
    job: JobStatus | None
    joints: list[JointStatus]
    nozzle: NozzleStatus
    faults: list[FaultStatus]
    conditions: dict[str, str]
    handler_errors: list[str]
    loop: LoopStatus
    scan: ScanRef | None
    plan: PlanRef | None
    events: EventsRef
    view_url: str | None


class JointInfo(BaseModel):
    name: str
    unit: str
    lower: float
    upper: float
    max_speed: float


class MachineInfo(BaseModel):
    name: str
    backend: str
    rate_hz: float
    joints: list[JointInfo]


class PlanExecution(BaseModel):
    duration_s: float
    passes: int
    points: list[int]
    slowdown: list[float]


class PlanInfo(BaseModel):
    """The current plan: its file (the format of ``shotcrete plan``), the planner's summary and how
    the spray job will execute it."""

    id: str
    scan_id: str
    file: str
    created: float
    loaded: bool
    target: dict[str, float]
    summary: dict[str, Any]
    execution: PlanExecution


class Report(BaseModel):
    """A spray job's report: outcome, tracking errors against the plan, predicted thickness."""

    id: str
    kind: str
    outcome: str
    plan_id: str
    plan_file: str | None
    started: float | None
    ended: float
    progress: dict[str, Any]
    tracking: dict[str, Any]
    thickness: dict[str, Any] | None
    plan_summary: dict[str, Any] | None


class EventInfo(BaseModel):
    seq: int
    time: float
    level: str
    kind: str
    message: str
