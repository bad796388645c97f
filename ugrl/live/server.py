"""``ugrl live CONFIG``: the live-guidance page, served by starlette + uvicorn.

The page (``static/``: plain HTML, JS and a canvas, no build step) talks to one websocket,
``/ws``. The server sends JSON events (``map``, ``status``, ``decision``, ``step``,
``command``, ``episode``, ``episode_end``, ``queue``, ``dropped``, ``error``, and for the
retrieval task ``frame``: a head-camera image with the detector's box); the page sends

* ``{"type": "command", "command": {...}, "decision": [episode, step]}``: a command in the
  log's own form (:func:`envs.user_commands.command_from_dict`); ``decision`` is optional;
* ``{"type": "pause"}``, ``{"type": "resume"}``;
* ``{"type": "task"}``: "fetch the medicine", one episode from the start to the goal.

Every message gets an answer: a malformed one (not JSON, not an object, wrong types, a
number out of range, nested too deeply, longer than :data:`MAX_MESSAGE`, a binary frame)
an ``error`` event, as does a command when :data:`ugrl.live.session.MAX_QUEUED` are already
waiting; the connection and the server go on.

Access: on a loopback address (``127.0.0.1``, ``::1``, ``localhost``) the page is open to
the local user. On any other address a token is required on every request and websocket
(``?token=``, an ``Authorization: Bearer`` header, or the cookie the first request sets).
Host headers are checked against the bound address (DNS rebinding), and a websocket
whose ``Origin`` is another site is refused.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hmac
import secrets
import socket
import threading
import time
from collections import deque
from collections.abc import Sequence
from http.cookies import SimpleCookie
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect

from envs.command_log import strict_json
from envs.user_commands import CommandError, command_from_dict
from ugrl.config import ConfigError, MapConfig, RunConfig
from ugrl.config_checks import load_config
from ugrl.live.session import Event, LiveSession
from ugrl.package_data import package_dir

STATIC = package_dir("ugrl.live", "static")
LOOPBACK = ("127.0.0.1", "::1", "localhost")
COOKIE = "ugrl_token"
MAX_MESSAGE = 4096
"""Longest websocket message accepted, in characters (a command is under 200)."""
MAX_FRAME = 64 << 20
"""Longest frame the server reads: a longer message than :data:`MAX_MESSAGE` up to this gets
an ``error`` event like any other malformed one; past it the server closes the connection
(code 1009) without reading it."""
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}


def make_session(
    config: RunConfig, out: Path, pace: float = 0.6, maps: Sequence[MapConfig] = ()
) -> LiveSession:
    """The retrieval session for a config with a ``retrieval:`` section, else navigation
    (over the config's map, then ``maps`` in turn)."""
    if config.retrieval is not None:
        if maps:
            raise ConfigError("--maps: the retrieval task runs on its config's map only")
        from ugrl.live.retrieval import RetrievalSession

        return RetrievalSession(config, out, pace)
    return LiveSession(config, out, pace, maps=maps)


def needs_token(host: str) -> bool:
    return host not in LOOPBACK


class TokenMiddleware:
    """Refuses every HTTP request and websocket that does not carry ``token``.

    The token is read from the ``token`` query parameter, an ``Authorization: Bearer``
    header or the ``ugrl_token`` cookie; a request authorised by the query parameter gets
    the cookie (``HttpOnly``, ``SameSite=Strict``) so the page's own files and websocket
    need not repeat it.
    """

    def __init__(self, app: ASGIApp, token: str) -> None:
        if not token:
            raise ValueError("the token must not be empty")
        self.app = app
        self.token = token

    def _given(self, scope: Scope) -> tuple[str | None, bool]:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if query.get("token"):
            return query["token"][0], True
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip(), False
        cookie: SimpleCookie = SimpleCookie()
        try:
            cookie.load(headers.get("cookie", ""))
        except Exception:
            return None, False
        return (cookie[COOKIE].value if COOKIE in cookie else None), False

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        given, from_query = self._given(scope)
        if given is None or not hmac.compare_digest(given.encode(), self.token.encode()):
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008, "reason": "token required"})
            else:
                response = PlainTextResponse("token required", status_code=403)
                await response(scope, receive, send)
            return
        if scope["type"] == "http" and from_query:
            cookie = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"

            async def send_with_cookie(message: Message) -> None:
                if message["type"] == "http.response.start":
                    message.setdefault("headers", [])
                    message["headers"] = [*message["headers"], (b"set-cookie", cookie.encode())]
                await send(message)

            await self.app(scope, receive, send_with_cookie)
            return
        await self.app(scope, receive, send)


class HostMiddleware:
    """Refuses requests whose ``Host`` header names another host (DNS rebinding)."""

    def __init__(self, app: ASGIApp, hosts: set[str]) -> None:
        self.app = app
        self.hosts = hosts

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket"):
            headers = dict(scope["headers"])
            host = headers.get(b"host", b"").decode("latin-1")
            name = urlsplit(f"//{host}").hostname or ""
            if name not in self.hosts:
                if scope["type"] == "websocket":
                    await send({"type": "websocket.close", "code": 1008, "reason": "bad host"})
                else:
                    await PlainTextResponse("bad host", status_code=400)(scope, receive, send)
                return
        await self.app(scope, receive, send)


class Hub:
    """Fans the session's events out to every connected page (thread-safe publish)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.clients: list[tuple[asyncio.AbstractEventLoop, asyncio.Queue[Event]]] = []
        self.last: dict[str, Event] = {}
        self.commands: deque[Event] = deque(maxlen=50)

    def publish(self, event: Event) -> None:
        with self.lock:
            if event["type"] in ("status", "decision", "step", "episode", "episode_end", "frame"):
                self.last[event["type"]] = event
            if event["type"] == "command":
                self.commands.append(event)
            clients = list(self.clients)
        for loop, queue in clients:
            with contextlib.suppress(RuntimeError):  # that page's loop is gone
                loop.call_soon_threadsafe(queue.put_nowait, event)

    def join(self, queue: asyncio.Queue[Event]) -> list[Event]:
        """Register a page; returns what it must see first (the current picture)."""
        with self.lock:
            self.clients.append((asyncio.get_running_loop(), queue))
            order = ("episode", "decision", "step", "episode_end", "frame")
            return [self.last[k] for k in order if k in self.last] + list(self.commands)

    def leave(self, queue: asyncio.Queue[Event]) -> None:
        with self.lock:
            self.clients = [(lp, q) for lp, q in self.clients if q is not queue]


def _decision(value: Any) -> tuple[int, int] | None:
    if value is None:
        return None
    if (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        return (value[0], value[1])
    raise CommandError(f"decision must be [episode, step], got {value!r}")


def handle_message(session: LiveSession, text: str) -> None:
    """Apply one message from the page; a malformed one raises ``CommandError``."""
    if len(text) > MAX_MESSAGE:
        raise CommandError(f"message longer than {MAX_MESSAGE} characters")
    try:
        message = strict_json(text)
    except RecursionError:
        raise CommandError("not JSON this server reads: nested too deeply") from None
    except ValueError as err:
        raise CommandError(f"not JSON this server reads: {err}") from None
    if not isinstance(message, dict):
        raise CommandError("a message must be a JSON object with a 'type'")
    kind = message.get("type")
    if kind == "command":
        data = message.get("command")
        if not isinstance(data, dict):
            raise CommandError("a command message needs a 'command' object")
        session.submit(command_from_dict(data), _decision(message.get("decision")))
    elif kind in ("pause", "resume"):
        session.set_paused(kind == "pause")
    elif kind == "task":
        session.request_task()
    elif kind == "next_map":
        session.next_map()
    else:
        shown = repr(kind) if len(repr(kind)) <= 80 else f"{repr(kind)[:77]}..."
        raise CommandError(
            f"unknown message type {shown}; known: command, pause, resume, task, next_map"
        )


def answer(session: LiveSession, message: Message) -> Event | None:
    """The reply to one websocket frame (``None``: it was applied and needs none). Every
    failure becomes an ``error`` event, so no frame can close the connection."""
    text = message.get("text")
    if text is None:
        return {"type": "error", "message": "binary frames are not read; send JSON text"}
    try:
        handle_message(session, text)
    except CommandError as err:
        return {"type": "error", "message": str(err)}
    except Exception as err:  # a bug must not cost the person the connection
        return {"type": "error", "message": f"message not applied ({type(err).__name__})"}
    return None


def create_app(session: LiveSession, token: str | None, hosts: set[str]) -> ASGIApp:
    """The page, its static files and the websocket, behind the host and token checks
    (``token=None``: no token; ``hosts``: the names a ``Host`` header may give)."""
    hub = Hub()
    session.subscribers.append(hub.publish)

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers=SECURITY_HEADERS)

    async def state(request: Request) -> Response:
        return JSONResponse({"map": session.map_event(), "status": session.status_event()})

    async def ws_endpoint(websocket: WebSocket) -> None:
        origin = websocket.headers.get("origin")
        host = websocket.headers.get("host", "")
        if origin is not None and urlsplit(origin).netloc != host:
            await websocket.close(code=1008, reason="cross-origin websocket refused")
            return
        await websocket.accept()
        queue: asyncio.Queue[Event] = asyncio.Queue()
        first = hub.join(queue)
        try:
            await websocket.send_json(session.map_event())
            await websocket.send_json(session.status_event())
            for event in first:
                await websocket.send_json(event)
            sender = asyncio.create_task(_send_events(websocket, queue))
            try:
                while True:
                    message = await websocket.receive()
                    if message["type"] == "websocket.disconnect":
                        break
                    reply = answer(session, message)
                    if reply is not None:
                        await websocket.send_json(reply)
            finally:
                sender.cancel()
        except (WebSocketDisconnect, RuntimeError, KeyError):
            pass
        finally:
            hub.leave(queue)

    app: ASGIApp = Starlette(
        routes=[
            Route("/", index),
            Route("/api/state", state),
            WebSocketRoute("/ws", ws_endpoint),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ]
    )
    if token is not None:
        app = TokenMiddleware(app, token)
    return HostMiddleware(app, hosts)


async def _send_events(websocket: WebSocket, queue: asyncio.Queue[Event]) -> None:
    while True:
        await websocket.send_json(await queue.get())


class LiveServer:
    """A live session and its web server; :meth:`serve` blocks, :meth:`start` runs it in a
    thread (for tests and notebooks). ``port=0`` picks a free port."""

    def __init__(
        self,
        config: RunConfig,
        out: Path,
        host: str = "127.0.0.1",
        port: int = 8765,
        pace: float = 0.6,
        token: str | None = None,
        maps: Sequence[MapConfig] = (),
    ) -> None:
        import uvicorn

        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.socket = socket.socket(family, socket.SOCK_STREAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:  # before the session: a port in use leaves nothing in ``out``
            self.socket.bind((host, port))
        except OSError as err:
            self.socket.close()
            raise OSError(f"cannot listen on {host}:{port}: {err.strerror or err}") from None
        try:
            self.session = make_session(config, out, pace, maps)
        except BaseException:
            self.socket.close()
            raise
        if token is None and needs_token(host):
            token = secrets.token_urlsafe(24)
        self.token = token
        self.host, self.port = host, int(self.socket.getsockname()[1])
        hosts = {host, "localhost", "127.0.0.1", "::1"} if not needs_token(host) else {host}
        app = create_app(self.session, token, hosts)
        self.server = uvicorn.Server(
            uvicorn.Config(
                app,
                log_level="warning",
                ws="websockets-sansio",
                ws_max_size=MAX_FRAME,
                lifespan="off",
            )
        )
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        name = f"[{self.host}]" if ":" in self.host else self.host
        query = "" if self.token is None else f"/?token={self.token}"
        return f"http://{name}:{self.port}{query}"

    def serve(self) -> None:
        self.session.start()
        try:
            self.server.run(sockets=[self.socket])
        finally:
            self.session.close()

    def start(self) -> None:
        self._thread = threading.Thread(target=self.serve, name="ugrl-live-http", daemon=True)
        self._thread.start()
        for _ in range(200):
            if self.server.started:
                return
            threading.Event().wait(0.025)
        raise RuntimeError("the live server did not start within 5 s")

    def stop(self) -> None:
        self.session.close()
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(5)
        self.socket.close()


def live_command(args: argparse.Namespace) -> int:
    config = load_config(args.config, getattr(args, "learner", None))
    out = Path(args.out or f"results/live/{time.strftime('%Y%m%d-%H%M%S')}")
    maps = [MapConfig(path=Path(path)) for path in getattr(args, "maps", None) or []]
    server = LiveServer(config, out, args.host, args.port, args.pace, args.token, maps)
    print(f"ugrl live: open {server.url}  (log: {server.session.log.path}; Ctrl-C stops)")
    with contextlib.suppress(KeyboardInterrupt):  # uvicorn re-raises the Ctrl-C it handled
        server.serve()
    print(f"stopped; replay with: ugrl replay {server.session.log.path}")
    return 0
