"""The labelling page's server (aiohttp), for ``soarguide label``: the dashboard's server style and CSS.

Routes:

- ``GET /``: ``web/label.html``; ``GET /static/...``: files of ``web/`` only;
- ``GET /api/labels``: the frames, which are labelled, the grid and the output file;
- ``GET /api/labels/{frame}``: a frame's labels as shown (``labels`` rows x cols of 0/1, ``source``
  'file', 'guess' or 'none');
- ``GET /api/frames/{frame}``: the frame's image file;
- ``POST /api/labels`` ``{"frame": NAME, "row": R, "col": C, "label": 0 or 1}``: one tile, written to
  the file at once (a script can label through it too); ``POST /api/labels/accept`` ``{"frame": NAME}``:
  the frame saved as shown.  Bad requests answer 400 with ``{"error": ...}``.

It listens on ``web.host`` (127.0.0.1 by default): the page writes files, so keep it local.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

from aiohttp import web

from soarguide.labeling import LabelError, LabelSession
from soarguide.resources import shipped_path
from soarguide.web import favicon   # the dashboard's icon handler

WEB_DIR = shipped_path("web")
SESSION_KEY = web.AppKey("label_session", LabelSession)
MAX_BODY = 4 * 1024


async def page(_request: web.Request) -> web.FileResponse:
    return web.FileResponse(WEB_DIR / "label.html")


async def listing(request: web.Request) -> web.Response:
    return web.json_response(request.app[SESSION_KEY].summary())


async def frame_labels(request: web.Request) -> web.Response:
    session = request.app[SESSION_KEY]
    name = request.match_info["frame"]
    try:
        # The first look at a frame may run the detector for its guess: off the event loop.
        loop = asyncio.get_running_loop()
        grid, source = await loop.run_in_executor(None, session.shown, name)
        height = await loop.run_in_executor(None, session.grid_height, name)
    except LabelError as exc:
        return web.json_response({"error": str(exc)}, status=404)
    return web.json_response({"frame": name, "labels": grid.tolist(), "source": source, "grid_height": height,
                              "labelled": name in session.labels})


async def frame_image(request: web.Request) -> web.StreamResponse:
    session = request.app[SESSION_KEY]
    name = request.match_info["frame"]
    if name not in session.frames:      # only the folder's own images, never a path
        raise web.HTTPNotFound()
    return web.FileResponse(session.frames_dir / name)


async def _body(request: web.Request) -> dict[str, Any]:
    try:
        body = await request.json()
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise LabelError("the body must be JSON") from None
    if not isinstance(body, dict):
        raise LabelError("the body must be a JSON object")
    return body


async def _write(request: web.Request, action) -> web.Response:
    """Run ``action(session, body)`` (which writes the labels file) and answer in JSON: 400 for a bad request,
    500 when the file cannot be written."""
    session = request.app[SESSION_KEY]
    try:
        body = await _body(request)
        await asyncio.get_running_loop().run_in_executor(None, action, session, body)
    except LabelError as exc:
        return web.json_response({"error": str(exc)}, status=400)
    except OSError as exc:
        return web.json_response({"error": f"cannot write {session.out}: {exc.strerror or exc}"}, status=500)
    return web.json_response({"ok": True, "labelled_tiles": session.tile_count()})


async def set_label(request: web.Request) -> web.Response:
    return await _write(request, lambda session, body: session.set(
        str(body.get("frame")), body.get("row"), body.get("col"), body.get("label")))


async def accept(request: web.Request) -> web.Response:
    return await _write(request, lambda session, body: session.accept(str(body.get("frame"))))


def create_label_app(session: LabelSession) -> web.Application:
    """The aiohttp Application factory for one labelling session."""
    wa = web.Application(client_max_size=MAX_BODY)
    wa[SESSION_KEY] = session
    wa.router.add_get("/", page)
    wa.router.add_get("/favicon.ico", favicon)
    wa.router.add_get("/api/labels", listing)
    wa.router.add_get("/api/labels/{frame}", frame_labels)
    wa.router.add_get("/api/frames/{frame}", frame_image)
    wa.router.add_post("/api/labels", set_label)
    wa.router.add_post("/api/labels/accept", accept)
    wa.router.add_static("/static/", WEB_DIR, follow_symlinks=False, show_index=False)
    return wa
