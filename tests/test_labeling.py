"""`soarguide label`: the session's file (resume, atomic, votes), the API a script can use, and the page in
headless Chromium (click, keys, resume), then `eval` reading what it wrote."""

import csv
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from aiohttp.test_utils import TestClient, TestServer

from soarguide.closedloop import free_port
from soarguide.label_server import create_label_app
from soarguide.labeling import LabelError, LabelSession
from soarguide.sim.render import sample_scenes

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture
def frames_dir(tmp_path):
    d = tmp_path / "newcam" / "frames"
    d.mkdir(parents=True)
    scenes = sample_scenes()
    for k, name in enumerate(("cumulus", "clear", "veil")):
        cv2.imwrite(str(d / f"CAM_0001_{k:05d}.jpg"), scenes[name])
    cv2.imwrite(str(d / "CAM_0002_00000.jpg"), cv2.flip(scenes["cumulus"], 1))
    return d


def rows_of(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_session_writes_as_it_goes_and_resumes(frames_dir):
    guess = lambda p: np.ones((3, 4), np.int8)          # noqa: E731  a detector that says yes everywhere
    s = LabelSession.open(frames_dir, None, 3, 4, guess)
    assert s.out == frames_dir.parent / "labels.csv" and not s.out.exists()
    assert s.shown("CAM_0001_00001.jpg")[1] == "guess"
    s.set("CAM_0001_00001.jpg", 0, 2, 0)                 # one click saves the frame as shown
    rows = rows_of(s.out)
    assert len(rows) == 12 and {r["label"] for r in rows} == {"0", "1"}
    assert [r for r in rows if r["label"] == "0"] == [{"frame": "CAM_0001_00001.jpg", "row": "0", "col": "2",
                                                       "label": "0", "votes": ""}]
    s.accept("CAM_0002_00000.jpg")
    assert len(rows_of(s.out)) == 24 and not s.out.with_name("labels.csv.tmp").exists()
    again = LabelSession.open(frames_dir, None, 3, 4, guess)       # a new session resumes
    grid, source = again.shown("CAM_0001_00001.jpg")
    assert source == "file" and grid[0, 2] == 0 and again.tile_count() == 24
    with pytest.raises(LabelError, match="outside"):
        again.set("CAM_0001_00001.jpg", 3, 0, 1)
    with pytest.raises(LabelError, match="0 or 1"):
        again.set("CAM_0001_00001.jpg", 0, 0, 2)
    with pytest.raises(LabelError, match="no frame"):
        again.set("../labels.csv", 0, 0, 1)
    with pytest.raises(LabelError, match="outside"):
        again.set("CAM_0001_00001.jpg", True, 0, 1)          # JSON true is not a row


def test_label_refuses_to_serve_beyond_this_machine(frames_dir):
    from soarguide.cli import main
    assert main(["label", str(frames_dir), "--set", "web.host='0.0.0.0'"]) == 2


def test_votes_of_untouched_tiles_are_kept(frames_dir):
    out = frames_dir.parent / "labels.csv"
    lines = ["frame,row,col,label,votes"] + [f"CAM_0001_00000.jpg,{r},{c},1,3" for r in range(3) for c in range(4)]
    out.write_text("\n".join(lines) + "\n")
    s = LabelSession.open(frames_dir, out, 3, 4)
    s.set("CAM_0001_00000.jpg", 1, 1, 0)
    votes = {(r["row"], r["col"]): r["votes"] for r in rows_of(out)}
    assert votes[("1", "1")] == "" and votes[("0", "0")] == "3"


def test_a_script_can_label_through_the_api(frames_dir):
    async def go():
        s = LabelSession.open(frames_dir, None, 3, 4)
        client = TestClient(TestServer(create_label_app(s)))
        await client.start_server()
        try:
            listing = await (await client.get("/api/labels")).json()
            assert [f["name"] for f in listing["frames"]][0] == "CAM_0001_00000.jpg"
            r = await client.post("/api/labels", json={"frame": "CAM_0001_00000.jpg", "row": 1, "col": 3, "label": 1})
            assert r.status == 200 and (await r.json())["labelled_tiles"] == 12
            bad = [{"frame": "nope.jpg", "row": 0, "col": 0, "label": 1},
                   {"frame": "CAM_0001_00000.jpg", "row": "0", "col": 0, "label": 1},
                   {"frame": "CAM_0001_00000.jpg", "row": 0, "col": 0, "label": True}]
            for body in bad:
                assert (await client.post("/api/labels", json=body)).status == 400
            assert (await client.post("/api/labels", data=b"not json")).status == 400
            assert (await client.get("/api/frames/..%2Flabels.csv")).status == 404
            assert (await client.get("/api/frames/CAM_0001_00000.jpg")).status == 200
            shown = await (await client.get("/api/labels/CAM_0001_00000.jpg")).json()
            assert shown["labels"][1][3] == 1 and shown["source"] == "file"
        finally:
            await client.close()
    import asyncio
    asyncio.run(go())
    assert len(rows_of(frames_dir.parent / "labels.csv")) == 12


@pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed (apt-get install -y chromium)")
def test_label_page_in_headless_chromium(frames_dir, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    port = free_port()
    out = tmp_path / "cam-labels.csv"
    proc = subprocess.Popen([sys.executable, "-m", "soarguide", "label", str(frames_dir), "--out", str(out),
                             "--set", f"web.port={port}"], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stderr], [], [], 0.5)
            if ready and "open http://" in proc.stderr.readline():
                break
        url = f"http://127.0.0.1:{port}/"
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_page(viewport={"width": 1100, "height": 900})
            page.goto(url)
            page.wait_for_selector(".tile")
            assert page.locator(".tile").count() == 12
            assert "guess" in page.inner_text("#source")              # the detector's guess, not saved
            guessed = page.locator(".tile.yes").count()
            page.locator(".tile").nth(5).click()
            page.wait_for_function("document.querySelector('#saved').textContent.includes('saved: 12')")
            assert page.locator(".tile.yes").count() != guessed
            page.keyboard.press("ArrowRight")
            page.wait_for_function("document.querySelector('#name').textContent.includes('(2 / 4)')")
            page.keyboard.press("Enter")                               # accept the second frame as shown
            page.wait_for_function("document.querySelector('#saved').textContent.includes('saved: 24')")
            page.reload()                                              # resumes at the first unlabelled frame
            page.wait_for_function("document.querySelector('#name').textContent.includes('(3 / 4)')")
            os.makedirs("artifacts", exist_ok=True)
            page.screenshot(path="artifacts/label.png", full_page=True)
            browser.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    rows = rows_of(out)
    assert len(rows) == 24 and {r["frame"] for r in rows} == {"CAM_0001_00000.jpg", "CAM_0001_00001.jpg"}
    tile5 = [r for r in rows if r["frame"] == "CAM_0001_00000.jpg" and (r["row"], r["col"]) == ("1", "1")]
    assert len(tile5) == 1
    # What it wrote is a data set `eval` reads (grouped by video: CAM_0001).
    shutil.copy(out, frames_dir.parent / "labels.csv")
    ev = subprocess.run([sys.executable, "-m", "soarguide", "eval", str(frames_dir.parent), "--json",
                         "--no-robustness"], capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    assert json.loads(ev.stdout)["tiles"] == 24
