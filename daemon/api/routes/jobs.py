"""POST /api/jobs/scan, /api/jobs/plan, /api/jobs/spray: start a job (202; its progress is in
the status). 409 when the machine's state does not allow it, 422 for bad values."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Depends, status

from daemon.api.deps import authorised, service
from daemon.api.models import JobAccepted, PlanRequest, SprayRequest
from daemon.service.core import Job, Service

router = APIRouter(prefix="/api/jobs", tags=["jobs"], dependencies=[Depends(authorised)])
Svc = Annotated[Service, Depends(service)]


def _accepted(svc: Service, job: Job) -> JobAccepted:
    return JobAccepted(id=job.id, kind=job.kind, state=svc.machine.state)


@router.post("/scan", status_code=status.HTTP_202_ACCEPTED, response_model=JobAccepted)
async def scan(svc: Svc) -> JobAccepted:
    """Scan the tunnel with the LiDAR from where the boom is, and process the cloud."""
    return _accepted(svc, svc.start_scan())


@router.post("/plan", status_code=status.HTTP_202_ACCEPTED, response_model=JobAccepted)
async def plan(svc: Svc, body: Annotated[PlanRequest | None, Body()] = None) -> JobAccepted:
    """Plan the spraying of the section in front of the boom from the last scan."""
    return _accepted(svc, svc.start_plan(body.overrides() if body else {}))


@router.post("/spray", status_code=status.HTTP_202_ACCEPTED, response_model=JobAccepted)
async def spray(svc: Svc, body: Annotated[SprayRequest | None, Body()] = None) -> JobAccepted:
    """Spray the loaded plan: approach, hold, every pass."""
    return _accepted(svc, await svc.start_spray(body.plan_id if body else None))
