"""The page's server: an ASGI app (Starlette) over a :class:`~chaintension.web.hub.Hub`.

Routes
------
``GET /``                       the page (static, shipped in the package; nothing fetched
                                from the internet: uPlot's built file is in ``static/``)
``WS /ws``                      the live feed: the layout once, then frames; the page may
                                send ``{"type": "watch", "points": [...]}``
``WS /ws/history``              playback of history files: ``?start=S&end=E&speed=N``
``GET /api/history``            the history files and their time spans
``GET /api/alarms``             the alarm list
``POST /api/login``             ``{"user", "password"}`` -> ``{"token"}`` (401 when wrong)
``POST /api/alarms/{id}/ack``   acknowledge; needs ``Authorization: Bearer <token>``
``POST /api/alarms/{id}/shelve``  ``{"minutes": M}``; needs the token
``GET /api/stats``              clients, frames, drops

State-changing routes need a login (:mod:`chaintension.web.auth`); repeated wrong logins
from one address are refused for a minute. Responses carry a Content-Security-Policy that
allows only the page's own origin.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from importlib.resources import files
from pathlib import Path
from typing import Protocol

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket

from ..errors import ChaintensionError
from .auth import Sessions
from .frames import face_frame
from .history import history_files, window_samples
from .hub import Hub

__all__ = ["AlarmBoard", "STATIC", "create_app"]

log = logging.getLogger("chaintension.web")

#: The page's files (HTML, JS, CSS, uPlot), inside the package.
STATIC = Path(str(files("chaintension.web") / "static"))

#: Wrong logins from one address within a minute before it is refused for a minute.
LOGIN_FAILURES_ALLOWED = 5

_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        "connect-src 'self'; frame-ancestors 'none'")


class AlarmBoard(Protocol):
    """What the page needs of the alarm engine."""

    def list(self) -> list[dict]: ...

    def acknowledge(self, alarm_id: str, user: str) -> dict: ...

    def shelve(self, alarm_id: str, user: str, seconds: float) -> dict: ...


class _NoAlarms:
    def list(self) -> list[dict]:
        return []

    def acknowledge(self, alarm_id: str, user: str) -> dict:
        raise KeyError(alarm_id)

    def shelve(self, alarm_id: str, user: str, seconds: float) -> dict:
        raise KeyError(alarm_id)


def _json(data, status: int = 200) -> JSONResponse:
    return JSONResponse(data, status_code=status, headers={"Cache-Control": "no-store"})


def create_app(hub: Hub, *, sessions: Sessions | None = None, alarms: AlarmBoard | None = None,
               history: str | Path | None = None, playback_rate_hz: float = 10.0) -> Starlette:
    """The page's ASGI app.

    Parameters
    ----------
    hub : Hub
        Frames of the live estimate (the producer publishes into it).
    sessions : Sessions, optional
        Users who may acknowledge and shelve; without it those routes answer 403.
    alarms : AlarmBoard, optional
    history : path, optional
        Folder of history files for playback.
    playback_rate_hz : float
        Frames per second of a history playback.
    """
    board = alarms or _NoAlarms()
    if alarms is not None:
        hub.alarms = board.list  # every frame carries the current alarm list
    failures: dict[str, list[float]] = {}

    if sessions is not None and not sessions.enabled:
        sessions = None  # an empty users file: nobody may log in or act

    def _user(request: Request) -> str | None:
        if sessions is None:
            return None
        head = request.headers.get("authorization", "")
        token = head[7:] if head.lower().startswith("bearer ") else None
        return sessions.user_of(token)

    async def page(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def login(request: Request) -> Response:
        if sessions is None:
            return _json({"error": "no users are configured: logins are off"}, 403)
        addr = request.client.host if request.client else "?"
        now = time.monotonic()
        recent = [t for t in failures.get(addr, []) if now - t < 60.0]
        failures[addr] = recent
        if len(recent) >= LOGIN_FAILURES_ALLOWED:
            return _json({"error": "too many wrong logins: wait a minute"}, 429)
        try:
            body = await request.json()
            user, password = str(body["user"]), str(body["password"])
        except (ValueError, KeyError, TypeError):
            return _json({"error": "expected JSON {user, password}"}, 400)
        token = sessions.login(user, password)
        if token is None:
            recent.append(now)
            log.warning("refused login for user %r from %s", user, addr)
            return _json({"error": "wrong user or password"}, 401)
        log.info("user %r logged in from %s", user, addr)
        return _json({"token": token, "user": user})

    async def alarm_list(request: Request) -> Response:
        return _json({"alarms": board.list()})

    async def _act(request: Request, action: str) -> Response:
        if sessions is None:
            return _json({"error": "no users are configured: alarm actions are off"}, 403)
        user = _user(request)
        if user is None:
            return _json({"error": "log in to " + action}, 401)
        alarm_id = request.path_params["alarm_id"]
        try:
            if action == "acknowledge":
                done = board.acknowledge(alarm_id, user)
            else:
                body = await request.json() if await request.body() else {}
                minutes = float(body.get("minutes", 60))
                if not 0 < minutes <= 24 * 60:
                    return _json({"error": "minutes: expected 0 < minutes <= 1440"}, 400)
                done = board.shelve(alarm_id, user, minutes * 60.0)
        except KeyError:
            return _json({"error": f"no alarm {alarm_id!r}"}, 404)
        except (ValueError, ChaintensionError) as exc:
            return _json({"error": str(exc)}, 409)
        log.info("alarm %s: %s by %r", alarm_id, action, user)
        return _json({"alarm": done})

    async def ack(request: Request) -> Response:
        return await _act(request, "acknowledge")

    async def shelve(request: Request) -> Response:
        return await _act(request, "shelve")

    async def history_list(request: Request) -> Response:
        if history is None:
            return _json({"files": []})
        try:
            return _json({"files": [f.to_json() for f in history_files(history)]})
        except ChaintensionError as exc:
            return _json({"error": str(exc)}, 404)

    async def stats(request: Request) -> Response:
        return _json(hub.stats())

    async def _receive_watch(ws: WebSocket, client) -> None:
        while True:
            msg = await ws.receive_text()
            try:
                data = json.loads(msg)
                if data.get("type") == "watch":
                    hub.set_watch(client, data.get("points", []))
            except (ValueError, AttributeError, ChaintensionError):
                continue  # a malformed message from a page is ignored

    async def feed(ws: WebSocket) -> None:
        await ws.accept()
        client = hub.connect()
        reader = asyncio.create_task(_receive_watch(ws, client))
        try:
            await ws.send_text(json.dumps(hub.layout.to_json()))
            while not client.closed.is_set() and not reader.done():
                get = asyncio.create_task(client.queue.get())
                closed = asyncio.create_task(client.closed.wait())
                done, pending = await asyncio.wait({get, closed, reader},
                                                   return_when=asyncio.FIRST_COMPLETED)
                for t in pending - {reader}:
                    t.cancel()
                if get in done:
                    await ws.send_text(json.dumps(hub.personalise(client, get.result())))
                    client.sent += 1
        except Exception as exc:  # noqa: BLE001 - a client gone in any way ends its feed
            log.debug("feed to client %d ended: %s", client.id, type(exc).__name__)
        finally:
            reader.cancel()
            hub.disconnect(client)
            with contextlib.suppress(Exception):
                await ws.close()

    async def playback(ws: WebSocket) -> None:
        await ws.accept()
        try:
            q = ws.query_params
            start, end = float(q["start"]), float(q["end"])
            speed = float(q.get("speed", "1"))
            if not 0 < speed <= 1000:
                raise ValueError("speed: expected 0 < speed <= 1000")
            if history is None:
                raise ChaintensionError("no history folder is configured")
            samples = window_samples(history_files(history), start, end,
                                     interval=speed / playback_rate_hz)
            await ws.send_text(json.dumps({**hub.layout.to_json(), "playback": True}))
            for s in samples:
                if hub.closing:
                    break
                await ws.send_text(json.dumps({**face_frame(hub.layout, s), "playback": True,
                                               "alarms": []}))
                await asyncio.sleep(1.0 / playback_rate_hz)
            await ws.send_text(json.dumps({"type": "end"}))
        except (KeyError, ValueError, ChaintensionError) as exc:
            with contextlib.suppress(Exception):
                await ws.send_text(json.dumps({"type": "error", "error": str(exc)}))
        except Exception as exc:  # noqa: BLE001 - a client gone in any way ends its playback
            log.debug("playback ended: %s", type(exc).__name__)
        finally:
            with contextlib.suppress(Exception):
                await ws.close()

    app = Starlette(routes=[
        Route("/", page),
        Route("/api/login", login, methods=["POST"]),
        Route("/api/alarms", alarm_list),
        Route("/api/alarms/{alarm_id}/ack", ack, methods=["POST"]),
        Route("/api/alarms/{alarm_id}/shelve", shelve, methods=["POST"]),
        Route("/api/history", history_list),
        Route("/api/stats", stats),
        WebSocketRoute("/ws", feed),
        WebSocketRoute("/ws/history", playback),
        Mount("/static", app=StaticFiles(directory=STATIC), name="static"),
    ], middleware=[Middleware(_SecurityHeaders)])
    return app


class _SecurityHeaders:
    """ASGI middleware: the page's Content-Security-Policy on every HTTP response."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                message = {**message, "headers": [
                    *message.get("headers", []), (b"content-security-policy", _CSP.encode()),
                    (b"x-content-type-options", b"nosniff")]}
            await send(message)

        await self.app(scope, receive, send_with_headers)
