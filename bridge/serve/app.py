"""The operator service's HTTP edge: a FastAPI application (served by uvicorn).

Commands (POST) need ``Authorization: Bearer TOKEN``; reads (the page, the corridor,
the state, the event timeline, the WebSocket) do not, which is why the service binds
127.0.0.1 unless told otherwise. Every command is answered at once: 200 with
``accepted: true``, or 409 with ``accepted: false`` and the reason; 404 for a vehicle
the service does not have, 401 for a missing or wrong token, 422 for a bad body, 503
once the guidance loop has stopped.
"""

from __future__ import annotations

import asyncio
import secrets
from importlib import resources
from typing import Annotated, Any

from fastapi import Depends, FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, ConfigDict, Field

from bridge.serve.desk import Answer, OperatorDesk, UnknownVehicle
from bridge.serve.service import Service

STREAM_PERIOD_S = 0.1
"""The WebSocket sends the fleet state (and the new timeline rows) at 10 Hz."""


class ReinsertBody(BaseModel):
    """When to reinsert: at the slot's first pass of D at or after now + ``after_s``, or
    at or after the service time ``not_before_s``; neither: the next pass."""

    model_config = ConfigDict(extra="forbid")
    after_s: float | None = Field(default=None, ge=0.0, le=86400.0, allow_inf_nan=False)
    not_before_s: float | None = Field(default=None, ge=0.0, allow_inf_nan=False)


class AnswerOut(BaseModel):
    command: str
    accepted: bool
    reason: str
    t_s: float
    vehicle: int | None = None
    model_config = ConfigDict(extra="allow")


BEARER = HTTPBearer(auto_error=False)


class TokenCheck:
    """A command's ``Authorization: Bearer TOKEN`` against the service's token."""

    def __init__(self, token: str) -> None:
        self.token = token.encode()

    def __call__(
        self, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)]
    ) -> None:
        if cred is None or cred.scheme.lower() != "bearer":
            raise HTTPException(
                401,
                "commands need the header 'Authorization: Bearer TOKEN' (the token file "
                "given to loiter-sitl serve)",
                headers={"WWW-Authenticate": "Bearer"},
            )
        if not secrets.compare_digest(cred.credentials.encode(), self.token):
            raise HTTPException(401, "wrong token", headers={"WWW-Authenticate": "Bearer"})


def create_app(service: Service, token: str) -> FastAPI:
    app = FastAPI(
        title="loiter-sitl operator service",
        version="1",
        description=(
            "The ground station of a fixed-wing corridor with a loiter lane: the fleet's "
            "state, the event timeline, and operator commands (reinsert, divert, cancel, "
            "hold, resume). Commands need a bearer token."
        ),
    )
    auth = [Depends(TokenCheck(token))]

    def desk() -> OperatorDesk:
        if service.desk is None or not service.running:
            why = service.stopped_reason or "the service is not running"
            raise HTTPException(503, f"no commands: {why}")
        return service.desk

    def answer(a: Answer) -> JSONResponse:
        body = a.to_json()
        service.record_answer(body)
        return JSONResponse(body, status_code=200 if a.accepted else 409)

    @app.exception_handler(RequestValidationError)
    async def bad_body(request: Request, exc: RequestValidationError) -> JSONResponse:
        problems = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err.get("loc", ()))
            problems.append(f"{where}: {err.get('msg', 'invalid')}")
        return JSONResponse(
            {"detail": "; ".join(problems) or "invalid request", "errors": problems},
            status_code=422,
        )

    @app.exception_handler(UnknownVehicle)
    async def unknown(request: Request, exc: UnknownVehicle) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def page() -> str:
        return resources.files("bridge.serve").joinpath("static/index.html").read_text()

    @app.get("/api/corridor", summary="The corridor to scale (lanes, points, patch, slots)")
    def corridor() -> dict[str, Any]:
        return service.corridor

    @app.get("/api/state", summary="The fleet now: vehicles, slots, separation, hold")
    def state() -> dict[str, Any]:
        return service.state()

    @app.get("/api/events", summary="Timeline rows (events, decisions, answers) after `since`")
    def events(since: int = 0) -> list[dict[str, Any]]:
        return service.events_since(since)

    @app.get("/api/alerts", summary="Recent alerts: refusals, lost links, deferrals, ...")
    def alerts() -> list[dict[str, Any]]:
        return service.alerts()

    @app.post(
        "/api/vehicles/{vehicle}/reinsert",
        response_model=AnswerOut,
        responses={409: {"model": AnswerOut}},
        dependencies=auth,
        summary="Reinsert a loiter UAV (next slot pass, or not before a time)",
    )
    def reinsert(vehicle: int, body: ReinsertBody | None = None) -> JSONResponse:
        b = body or ReinsertBody()
        return answer(desk().reinsert(vehicle, after_s=b.after_s, not_before_s=b.not_before_s))

    @app.post(
        "/api/vehicles/{vehicle}/divert",
        response_model=AnswerOut,
        responses={409: {"model": AnswerOut}},
        dependencies=auth,
        summary="Divert a main-lane UAV into a free loiter slot (planned at once)",
    )
    def divert(vehicle: int) -> JSONResponse:
        return answer(desk().divert(vehicle))

    @app.post(
        "/api/vehicles/{vehicle}/cancel",
        response_model=AnswerOut,
        responses={409: {"model": AnswerOut}},
        dependencies=auth,
        summary="Cancel a pending reinsertion request",
    )
    def cancel(vehicle: int) -> JSONResponse:
        return answer(desk().cancel(vehicle))

    @app.post(
        "/api/hold",
        response_model=AnswerOut,
        responses={409: {"model": AnswerOut}},
        dependencies=auth,
        summary="Hold: no new decisions (plans already flying continue)",
    )
    def hold() -> JSONResponse:
        return answer(desk().hold())

    @app.post(
        "/api/resume",
        response_model=AnswerOut,
        responses={409: {"model": AnswerOut}},
        dependencies=auth,
        summary="Resume decisions after a hold",
    )
    def resume() -> JSONResponse:
        return answer(desk().resume())

    @app.websocket("/ws")
    async def stream(ws: WebSocket) -> None:
        """The fleet state at 10 Hz, with the timeline rows new since the last message
        (the first message carries the corridor and the recent timeline)."""
        await ws.accept()
        seq = 0
        try:
            first = True
            while True:
                st = await asyncio.to_thread(service.state)
                rows = await asyncio.to_thread(service.events_since, seq)
                if rows:
                    seq = rows[-1]["seq"]
                msg: dict[str, Any] = {"state": st, "events": rows}
                if first:
                    msg["corridor"] = service.corridor
                    first = False
                await ws.send_json(msg)
                await asyncio.sleep(STREAM_PERIOD_S)
        except (WebSocketDisconnect, RuntimeError):
            return

    return app
