"""The dashboard server: routes, control tokens, bad input, path traversal."""

import asyncio
import json

import pytest
from aiohttp import WSMsgType
from aiohttp.test_utils import TestClient, TestServer

from soarguide.app import App
from soarguide.settings import load_settings
from soarguide.web import create_web_app
from fakes import FakeVehicle


def run(coro):
    return asyncio.run(coro)


async def _client(token="", tmp_path=None):
    overrides = [f"web.token={json.dumps(token)}", "app.plugins=['cloud_divert']"]
    app = App(load_settings(None, overrides), FakeVehicle())
    client = TestClient(TestServer(create_web_app(app)))
    await client.start_server()
    return app, client


def test_state_frame_and_page(monkeypatch):
    monkeypatch.delenv("SOARGUIDE_TOKEN", raising=False)

    async def go():
        app, c = await _client()
        try:
            r = await c.get("/api/state")
            assert r.status == 200
            s = await r.json()
            assert {"vehicle", "detector", "skymap", "guidance", "events", "time"} <= set(s)
            assert s["detector"]["method"] == "tile_classifier" and s["detector"]["fallback_reason"] is None
            assert s["control"]["token_configured"] is False
            # No internal monotonic stamps: times are flight seconds or ages in seconds.
            assert "last_update" not in s["vehicle"] and "t" not in s["skymap"]
            assert 0.0 <= s["vehicle"]["telemetry_age_s"] < 5.0
            assert (await c.get("/api/frame.jpg")).status == 503  # no frame yet
            app.last_frame_jpeg = b"\xff\xd8jpeg"
            r = await c.get("/api/frame.jpg")
            assert r.status == 200 and r.content_type == "image/jpeg"
            page = await (await c.get("/")).text()
            assert "soarguide" in page and "/static/app.js" in page
            assert (await c.get("/static/app.js")).status == 200
        finally:
            await c.close()
    run(go())


def test_controls_need_the_right_token(monkeypatch):
    monkeypatch.delenv("SOARGUIDE_TOKEN", raising=False)

    async def go():
        app, c = await _client(token="s3cret-token-123")
        try:
            assert (await c.post("/api/guidance", json={"enabled": False})).status == 401
            wrong = {"Authorization": "Bearer nope"}
            assert (await c.post("/api/guidance", json={"enabled": False}, headers=wrong)).status == 401
            ok = {"Authorization": "Bearer s3cret-token-123"}
            r = await c.post("/api/guidance", json={"enabled": False}, headers=ok)
            assert r.status == 200 and app.guidance_enabled is False
            assert (await c.post("/api/guidance", data="{not json", headers=ok)).status == 400
            assert (await c.post("/api/guidance", json={"enabled": "yes"}, headers=ok)).status == 400
            assert (await c.post("/api/scan", headers=ok)).status == 200 and app.take_scan_request()
            assert (await c.post("/api/scan", data=b"x" * 100_000, headers=ok)).status == 413
        finally:
            await c.close()
    run(go())


def test_without_a_configured_token_controls_are_refused(monkeypatch):
    monkeypatch.delenv("SOARGUIDE_TOKEN", raising=False)

    async def go():
        app, c = await _client()
        try:
            r = await c.post("/api/guidance", json={"enabled": False}, headers={"Authorization": "Bearer "})
            assert r.status == 401 and app.guidance_enabled is True
        finally:
            await c.close()
    run(go())


@pytest.mark.parametrize("path", ["/static/../soarguide/settings.py", "/static/%2e%2e/pyproject.toml",
                                  "/static/..%2fpyproject.toml", "/nope", "/static/"])
def test_nothing_outside_web_is_served(path):
    async def go():
        _, c = await _client()
        try:
            r = await c.get(path)
            assert r.status in (400, 403, 404)
            assert "[project]" not in await r.text()
        finally:
            await c.close()
    run(go())


def test_websocket_pushes_state_and_shrugs_off_garbage():
    async def go():
        app, c = await _client()
        try:
            ws = await c.ws_connect("/ws")
            await ws.send_str("{garbage")
            await ws.send_bytes(b"\x00\x01")
            msg = await asyncio.wait_for(ws.receive(), 5)
            assert msg.type == WSMsgType.TEXT and "vehicle" in json.loads(msg.data)
            msg = await asyncio.wait_for(ws.receive(), 5)
            assert msg.type == WSMsgType.TEXT
            await ws.close()
            assert (await c.get("/api/state")).status == 200  # the app is unaffected
        finally:
            await c.close()
    run(go())


@pytest.mark.parametrize("token", ["change-me", "short"])
def test_a_placeholder_or_short_token_never_gives_control(monkeypatch, token):
    monkeypatch.delenv("SOARGUIDE_TOKEN", raising=False)

    async def go():
        app, c = await _client(token=token)
        try:
            r = await c.post("/api/guidance", json={"enabled": False}, headers={"Authorization": f"Bearer {token}"})
            return r.status, app.guidance_enabled
        finally:
            await c.close()
    assert run(go()) == (401, True)


def test_the_service_unit_refuses_a_missing_or_placeholder_token(tmp_path):
    """The ExecStartPre check of deploy/soarguide.service, run as systemd would (with $$ unescaped)."""
    import re
    import subprocess
    from conftest import REPO
    unit = (REPO / "deploy" / "soarguide.service").read_text()
    check = re.search(r"^ExecStartPre=/bin/sh -c '(.*)'$", unit, re.M).group(1).replace("$$", "$")
    for token, ok in (("", False), ("change-me", False), ("short", False), ("a-real-token-4f9c2", True)):
        r = subprocess.run(["/bin/sh", "-c", check], env={"SOARGUIDE_TOKEN": token}, capture_output=True)
        assert (r.returncode == 0) is ok, token
