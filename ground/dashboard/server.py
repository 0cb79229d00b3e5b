"""The dashboard's web server (aiohttp, on a thread of its own with its own event loop).

Routes (every one behind the token when there is one):

* ``GET /``: the page; ``GET /static/...``: its script and style (shipped in the
  package: no CDN, no tile server);
* ``GET /api/info``: ``{"mode": "live" | "replay", "commands": bool, "map": {...},
  "t_start", "t_end"}`` (the map of :func:`~uavcov.ground.dashboard.frames.static_map`);
* ``GET /api/stream``: server-sent events, one ``data:`` JSON frame each (the first is the
  full state, ``reset`` true); live: a frame whenever the station pushes one (a few Hz);
  replay: from ``?t=`` (wall s) at ``?speed=`` (0: that instant only);
* ``GET /api/stats``: what the web side costs: frames pushed, CPU s the station spent
  building them, CPU s of this server's thread, CPU s of the whole process;
* ``POST /api/command`` (live only): ``{"command": "rtl" | "pause" | "resume", "uavs":
  [2]}`` or ``{"command": ..., "all": true}`` -> the acknowledged result
  (:class:`~uavcov.ground.fleet_commands.CommandResult` as JSON); 400 naming the bad
  field. It must be ``application/json`` from the page's own origin (a web page elsewhere
  cannot make the operator's browser send one).

Bound to loopback by default; any other address needs a token (``Authorization: Bearer
T``, ``?token=T`` once, then a cookie).
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import logging
import secrets
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any

from aiohttp import web

from uavcov.common.errors import InputError

from ..fleet_commands import parse_request
from .feed import LiveFeed, RecordedMission
from .frames import Cursor

__all__ = ["DashboardServer", "HttpOptions", "parse_http_address"]

log = logging.getLogger("uavcov.ground.dashboard")

_COOKIE = "uavcov_token"
_KEEPALIVE_S = 10.0
_COMMAND_WAIT_S = 20.0


def parse_http_address(text: str, flag: str = "--http") -> tuple[str, int]:
    """``HOST:PORT`` (IPv6 as ``[::1]:8080``) -> (host, port); InputError naming ``flag``."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise InputError("command line", flag, f"{text!r} is not HOST:PORT (e.g. "
                                               "127.0.0.1:8080)")
    return host, int(port)


def is_loopback(host: str) -> bool:
    """``host`` is a loopback address (or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class HttpOptions:
    """Where to serve, and the token (required, and made up if None, off loopback)."""

    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None

    def resolved(self) -> HttpOptions:
        if self.token is None and not is_loopback(self.host):
            return HttpOptions(self.host, self.port, secrets.token_urlsafe(18))
        return self


def _asset(name: str) -> bytes:
    return resources.files("uavcov.ground.dashboard").joinpath("static", name).read_bytes()


_TYPES = {"app.js": "text/javascript", "app.css": "text/css", "index.html": "text/html"}


class DashboardServer:
    """Serves ``source`` (live or recorded) on ``opts``; :meth:`start` returns the URL."""

    def __init__(self, source: LiveFeed | RecordedMission, opts: HttpOptions) -> None:
        self.source = source
        self.opts = opts.resolved()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None
        self.url = ""
        self.port = 0
        self._clients = 0  # event streams open now

    # ---- lifecycle --------------------------------------------------------------------

    def start(self, timeout_s: float = 10.0) -> str:
        """Bind and serve on a background thread; the page's URL (with ``?token=`` when
        there is one). OSError (e.g. the port is taken) is raised here."""
        ready = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._bind())
            except BaseException as exc:  # noqa: BLE001 - handed to start()'s caller
                failure.append(exc)
                ready.set()
                loop.close()
                return
            ready.set()
            loop.run_forever()
            loop.run_until_complete(self._unbind())
            loop.close()

        self._thread = threading.Thread(target=run, name="dashboard", daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s):
            raise TimeoutError(f"the dashboard did not start within {timeout_s:g} s")
        if failure:
            raise failure[0]
        host = f"[{self.opts.host}]" if ":" in self.opts.host else self.opts.host
        self.url = f"http://{host}:{self.port}/"
        if self.opts.token:
            self.url += f"?token={self.opts.token}"
        return self.url

    def stop(self) -> None:
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(loop.stop)
        thread.join(timeout=10.0)
        self._loop = self._thread = None

    async def _bind(self) -> None:
        app = web.Application(middlewares=[self._guard])
        app.add_routes([
            web.get("/", self._index), web.get("/static/{name}", self._static),
            web.get("/api/info", self._info), web.get("/api/stream", self._stream),
            web.get("/api/stats", self._stats),
            web.post("/api/command", self._command),
        ])
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False,
                                     shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.opts.host, self.opts.port)
        await site.start()
        addresses = self._runner.addresses  # the port picked when asked for port 0
        self.port = int(addresses[0][1]) if addresses else self.opts.port

    async def _unbind(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()

    # ---- access -----------------------------------------------------------------------

    @web.middleware
    async def _guard(self, request: web.Request,
                     handler: Callable[[web.Request], Awaitable[web.StreamResponse]]) \
            -> web.StreamResponse:
        token = self.opts.token
        if token is None:
            return await handler(request)
        given = (request.headers.get("Authorization", "").removeprefix("Bearer ").strip()
                 or request.query.get("token") or request.cookies.get(_COOKIE) or "")
        if not hmac.compare_digest(given.encode(), token.encode()):
            return web.json_response({"error": "a valid token is required (open the URL "
                                               "the ground station printed)"}, status=401)
        response = await handler(request)
        if request.query.get("token") and not response.prepared:
            response.set_cookie(_COOKIE, token, httponly=True, samesite="Strict")
        return response

    # ---- routes -----------------------------------------------------------------------

    async def _index(self, _request: web.Request) -> web.Response:
        return web.Response(body=_asset("index.html"), content_type="text/html")

    async def _static(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in _TYPES or name == "index.html":
            raise web.HTTPNotFound()
        return web.Response(body=_asset(name), content_type=_TYPES[name],
                            headers={"Cache-Control": "no-cache"})

    async def _info(self, _request: web.Request) -> web.Response:
        src = self.source
        doc: dict[str, Any] = {"map": src.static}
        if isinstance(src, LiveFeed):
            doc.update(mode="live", commands=src.accepts_commands)
        else:
            doc.update(mode="replay", commands=False, t_start=src.t_start, t_end=src.t_end)
        return web.json_response(doc)

    async def _stats(self, _request: web.Request) -> web.Response:
        src = self.source
        frames, build = ((src.serial, src.build_cpu_s) if isinstance(src, LiveFeed)
                         else (len(src.frames), 0.0))
        return web.json_response({
            "frames": frames, "frame_build_cpu_s": round(build, 6),
            "web_thread_cpu_s": round(time.thread_time(), 6),  # this loop's thread
            "process_cpu_s": round(time.process_time(), 6), "clients": self._clients})

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                           "Cache-Control": "no-cache",
                                           "X-Accel-Buffering": "no"})
        await resp.prepare(request)
        self._clients += 1
        try:
            with contextlib.suppress(ConnectionResetError, asyncio.CancelledError):
                if isinstance(self.source, LiveFeed):
                    await self._stream_live(self.source, resp)
                else:
                    await self._stream_replay(self.source, request, resp)
        finally:
            self._clients -= 1
        return resp

    @staticmethod
    async def _send(resp: web.StreamResponse, frame: dict[str, Any]) -> None:
        data = json.dumps(frame, separators=(",", ":"))
        await resp.write(f"data: {data}\n\n".encode())

    async def _stream_live(self, feed: LiveFeed, resp: web.StreamResponse) -> None:
        loop = asyncio.get_running_loop()
        woken = asyncio.Event()
        def wake() -> None:
            loop.call_soon_threadsafe(woken.set)

        stop = feed.listen(wake)
        cursor = Cursor()
        try:
            while True:
                woken.clear()
                frame, cursor = feed.since(cursor)
                await self._send(resp, frame)
                try:
                    await asyncio.wait_for(woken.wait(), _KEEPALIVE_S)
                except TimeoutError:
                    await resp.write(b": keep-alive\n\n")
                    await asyncio.wait_for(woken.wait(), None)
        finally:
            stop()

    async def _stream_replay(self, rec: RecordedMission, request: web.Request,
                             resp: web.StreamResponse) -> None:
        try:
            t = float(request.query.get("t", rec.t_start))
            speed = float(request.query.get("speed", "1"))
        except ValueError:
            await self._send(resp, {"error": "t and speed must be numbers"})
            return
        full, k = rec.at(t)
        await self._send(resp, full)
        if speed <= 0:
            while True:  # that instant only: keep the connection until the page leaves
                await asyncio.sleep(_KEEPALIVE_S)
                await resp.write(b": keep-alive\n\n")
        prev = float(full["t"])
        for frame in rec.frames[k:]:
            # playback pacing: recorded wall time between frames, divided by the speed
            await asyncio.sleep(max(0.0, (float(frame["t"]) - prev) / speed))
            prev = float(frame["t"])
            await self._send(resp, frame)
        await self._send(resp, {"t": prev, "end": True})

    async def _command(self, request: web.Request) -> web.Response:
        feed = self.source
        if not isinstance(feed, LiveFeed) or not feed.accepts_commands:
            return web.json_response({"error": "this dashboard takes no commands (a "
                                               "replay)"}, status=409)
        origin = request.headers.get("Origin")
        if origin is not None and origin.rstrip("/") != f"{request.scheme}://{request.host}":
            return web.json_response({"error": f"origin {origin} may not send commands"},
                                     status=403)
        if request.content_type != "application/json":
            return web.json_response({"error": "the request must be application/json"},
                                     status=415)
        try:
            doc = await request.json()
        except ValueError:
            return web.json_response({"error": "the body is not JSON"}, status=400)
        fleet = tuple(u["id"] for u in feed.static["uavs"])
        try:
            command, uavs = parse_request(doc, fleet, "POST /api/command")
        except InputError as exc:
            return web.json_response({"error": str(exc)}, status=400)
        log.info("operator command", extra={"command": command, "uavs": uavs,
                                            "remote": request.remote})
        fut = feed.command(command, uavs, source=f"dashboard ({request.remote})")
        try:
            result = await asyncio.wait_for(asyncio.wrap_future(fut), _COMMAND_WAIT_S)
        except TimeoutError:
            return web.json_response({"error": "the ground station did not answer"},
                                     status=504)
        return web.json_response(result.to_dict())
