"""The FastAPI application over a running :class:`~daemon.service.core.Service`.

Errors a client can act on are one clear line in ``detail``: 401 (no or wrong bearer token), 404,
409 (not allowed in the machine's current state, and why), 422 (invalid request: which field and
what is wrong), 503 (starting or shutting down). The dashboard's static files are mounted last,
under /ui/, so they can never hide an /api route; / redirects there.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from pathlib import Path

from fastapi import FastAPI, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from daemon import __version__
from daemon.api.auth import Auth
from daemon.api.hub import StatusHub
from daemon.api.routes import commands, events, jobs, plan, reports
from daemon.api.routes import status as status_routes
from daemon.api.routes import ws as ws_routes
from daemon.service.core import InvalidRequest, Service, Unavailable
from daemon.service.jobs import JobError
from daemon.service.machine import Refused

WEB_DIR = Path(__file__).resolve().parent.parent.parent / "web"


def _field(loc: tuple[object, ...]) -> str:
    return ".".join(str(p) for p in loc) or "request"


def _detail(status_code: int, detail: str) -> JSONResponse:
    return JSONResponse({"detail": detail}, status_code=status_code)


def _handler(status_code: int) -> Callable[[Request, Exception], Awaitable[JSONResponse]]:
    async def handle(_: Request, exc: Exception) -> JSONResponse:
        return _detail(status_code, str(exc))

    return handle


def create_app(service: Service, auth: Auth, hub: StatusHub, web_dir: Path | None = WEB_DIR) -> FastAPI:
    app = FastAPI(title="shotcrete", version=__version__, docs_url="/api/docs",
                  openapi_url="/api/openapi.json", redoc_url=None)
    app.state.service = service
    app.state.auth = auth
    app.state.hub = hub

    # the service's refusals, each one line in ``detail`` with its status
    for exc_type, code in ((Refused, status.HTTP_409_CONFLICT), (JobError, status.HTTP_409_CONFLICT),
                           (InvalidRequest, status.HTTP_422_UNPROCESSABLE_CONTENT),
                           (Unavailable, status.HTTP_503_SERVICE_UNAVAILABLE)):
        app.add_exception_handler(exc_type, _handler(code))

    @app.exception_handler(RequestValidationError)
    async def validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = exc.errors()
        lines = [f"{_field(tuple(e['loc']))}: {e['msg']}" for e in errors]
        return JSONResponse({"detail": "invalid request: " + "; ".join(lines),
                             "errors": [{"field": _field(tuple(e["loc"])), "message": e["msg"]}
                                        for e in errors]},
                            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)

    for module in (status_routes, jobs, commands, plan, reports, events, ws_routes):
        app.include_router(module.router)

    @app.get("/", include_in_schema=False)
    def root() -> RedirectResponse:
        return RedirectResponse("/ui/")

    if web_dir is not None and web_dir.is_dir():
        app.mount("/ui", StaticFiles(directory=web_dir, html=True), name="ui")
    return app
