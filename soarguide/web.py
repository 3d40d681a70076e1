"""The dashboard server (aiohttp): the page, a JSON state, the annotated frame, a WebSocket.

Routes:

- ``GET /``: the page (``web/index.html``); ``GET /static/...``: files of
  ``web/`` only (aiohttp's static handler refuses paths that leave it);
- ``GET /api/state``: the JSON snapshot; ``GET /api/frame.jpg``: the latest
  detector overlay; ``GET /ws``: the state pushed ``web.push_hz`` times a
  second (client messages are ignored; malformed ones do not hurt);
- ``POST /api/guidance`` ``{"enabled": bool}`` and ``POST /api/scan``:
  control, with ``Authorization: Bearer TOKEN`` (``web.token`` or env
  ``SOARGUIDE_TOKEN``), compared in constant time.  Without a configured
  token they answer 401 and the page is read-only.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import os
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from soarguide.resources import shipped_path

log = logging.getLogger("soarguide.web")

WEB_DIR = shipped_path("web")
APP_KEY = web.AppKey("soarguide_app", object)
MAX_BODY = 16 * 1024


def _token(app: Any) -> str:
    return app.settings.web.token or os.environ.get("SOARGUIDE_TOKEN", "")


# Tokens that are shipped as placeholders: never accepted for control, whatever the configuration says.
PLACEHOLDER_TOKENS = {"change-me", "changeme", "token", "secret", "password"}
MIN_TOKEN_LENGTH = 12


def token_problem(token: str) -> str | None:
    """Why a configured control token must not be used (the dashboard stays read-only), or None."""
    if not token:
        return None   # no token: read-only by design
    if token.lower() in PLACEHOLDER_TOKENS:
        return f"the control token is the placeholder {token!r}"
    if len(token) < MIN_TOKEN_LENGTH:
        return f"the control token is shorter than {MIN_TOKEN_LENGTH} characters"
    return None


def _authorised(request: web.Request) -> bool:
    expected = _token(request.app[APP_KEY])
    given = request.headers.get("Authorization", "")
    if not expected or token_problem(expected) or not given.startswith("Bearer "):
        return False
    return hmac.compare_digest(given[len("Bearer "):].encode(), expected.encode())


async def index(request: web.Request) -> web.StreamResponse:
    return web.FileResponse(WEB_DIR / "index.html")


async def state(request: web.Request) -> web.Response:
    snap = request.app[APP_KEY].snapshot()
    snap["control"] = {"token_required": True, "token_configured": bool(_token(request.app[APP_KEY]))}
    return web.json_response(snap, dumps=lambda o: json.dumps(o, default=str))


async def frame(request: web.Request) -> web.Response:
    jpeg = request.app[APP_KEY].last_frame_jpeg
    if jpeg is None:
        return web.Response(status=503, text="no frame yet")
    return web.Response(body=jpeg, content_type="image/jpeg", headers={"Cache-Control": "no-store"})


async def _json_body(request: web.Request) -> dict:
    if request.content_length is not None and request.content_length > MAX_BODY:
        raise web.HTTPRequestEntityTooLarge(max_size=MAX_BODY, actual_size=request.content_length)
    try:
        body = await request.json() if request.can_read_body else {}
    except (ValueError, UnicodeDecodeError):
        raise web.HTTPBadRequest(text="body is not valid JSON") from None
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(text="body must be a JSON object")
    return body


async def favicon(request: web.Request) -> web.Response:
    return web.FileResponse(WEB_DIR / "favicon.svg", headers={"Content-Type": "image/svg+xml"})


async def set_guidance(request: web.Request) -> web.Response:
    if not _authorised(request):
        raise web.HTTPUnauthorized(text="missing or wrong bearer token", headers={"WWW-Authenticate": "Bearer"})
    body = await _json_body(request)
    enabled = body.get("enabled")
    if not isinstance(enabled, bool):
        raise web.HTTPBadRequest(text='expected {"enabled": true|false}')
    app = request.app[APP_KEY]
    app.guidance_enabled = enabled
    if enabled:
        app.authority.reenable()   # a person takes responsibility again after an operator override
    app.event("guidance_" + ("enabled" if enabled else "paused"), "from the dashboard")
    return web.json_response({"enabled": enabled})


async def request_scan(request: web.Request) -> web.Response:
    if not _authorised(request):
        raise web.HTTPUnauthorized(text="missing or wrong bearer token", headers={"WWW-Authenticate": "Bearer"})
    await _json_body(request)
    request.app[APP_KEY].request_scan()
    return web.json_response({"scan": "requested"})


async def websocket(request: web.Request) -> web.WebSocketResponse:
    ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=4096)
    await ws.prepare(request)
    app = request.app[APP_KEY]
    period = 1.0 / app.settings.web.push_hz

    async def pusher() -> None:
        while not ws.closed:
            await ws.send_str(json.dumps(app.snapshot(), default=str))
            await asyncio.sleep(period)

    task = asyncio.create_task(pusher())
    try:
        async for msg in ws:  # the page sends nothing we act on; garbage is ignored
            if msg.type == WSMsgType.ERROR:
                break
    finally:
        task.cancel()
    return ws


def create_web_app(app: Any) -> web.Application:
    """The aiohttp Application factory; ``app`` is the running soarguide App."""
    wa = web.Application(client_max_size=MAX_BODY)
    wa[APP_KEY] = app
    wa.router.add_get("/", index)
    wa.router.add_get("/api/state", state)
    wa.router.add_get("/favicon.ico", favicon)
    wa.router.add_get("/api/frame.jpg", frame)
    wa.router.add_get("/ws", websocket)
    wa.router.add_post("/api/guidance", set_guidance)
    wa.router.add_post("/api/scan", request_scan)
    wa.router.add_static("/static/", WEB_DIR, follow_symlinks=False, show_index=False)
    return wa


async def start_web(app: Any) -> web.AppRunner:
    runner = web.AppRunner(create_web_app(app), access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, app.settings.web.host, app.settings.web.port)
    await site.start()
    log.info("event=dashboard_listening url=http://%s:%d/", app.settings.web.host, app.settings.web.port)
    problem = token_problem(_token(app))
    if problem:
        app.event("control_disabled", f"{problem}: the dashboard is read-only until a real token is set")
    return runner
