"""The dashboard in a real headless Chromium against a running demo.

Needs Debian's chromium (``.ci/run`` installs it) and the playwright Python
package pointed at it with ``executable_path`` (browsers cannot be
downloaded here).  The screenshot lands in ``artifacts/dashboard.png``.
"""

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time

import pytest

from conftest import REPO
from soarguide.closedloop import free_port

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture
def demo(tmp_path):
    port = free_port()
    env = {**os.environ, "SOARGUIDE_TOKEN": ""}
    proc = subprocess.Popen([sys.executable, "-m", "soarguide", "demo", "--speedup", "15",
                             "--set", f"web.port={port}", "--set", f"app.recorder_path='{tmp_path / 'rec.jsonl'}'"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=tmp_path)
    url = None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and url is None:
        if proc.poll() is not None:
            pytest.fail(f"demo exited with {proc.returncode}")
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline()
            if "dashboard at" in line:
                url = line.split("dashboard at ", 1)[1].split()[0]
    assert url, "the demo never printed its dashboard URL"
    yield url, proc
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed (apt-get install -y chromium)")
def test_dashboard_in_headless_chromium(demo):
    playwright = pytest.importorskip("playwright.sync_api")
    link, proc = demo
    url = link.split("#", 1)[0]              # the bare address, without the demo's control token
    assert "#token=" in link                 # the demo prints a link that carries one
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 1400})
        page.goto(url)
        assert page.request.get(url + "favicon.ico").status == 200
        # State arrives over the WebSocket and fills the vehicle panel.
        page.wait_for_function("document.querySelector('#link').textContent.includes('live')", timeout=20000)
        page.wait_for_function("document.querySelector('#vehicle').textContent.includes(' m')", timeout=20000)
        first_alt = page.inner_text("#vehicle")
        assert "tile classifier" in page.inner_text("#fps")   # which detector is flying is on screen
        # The annotated frame loads and changes.
        page.wait_for_function("document.querySelector('#frame').naturalWidth > 0", timeout=20000)
        src1 = page.get_attribute("#frame", "src")
        page.wait_for_timeout(1500)
        assert page.get_attribute("#frame", "src") != src1
        assert page.evaluate("document.querySelector('#frame').naturalWidth") == 1024
        page.wait_for_function(f"document.querySelector('#vehicle').textContent !== {json.dumps(first_alt)}",
                               timeout=20000)
        # The sky map drew evidence cells (their fill has blue 60 and red from 80), not only its rings and
        # labels (which alone draw about 4000 pixels of other colours).
        page.wait_for_timeout(1500)
        drawn = page.evaluate("""() => { const c = document.querySelector('#sky');
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let n = 0; for (let i = 0; i < d.length; i += 4)
              if (d[i + 3] > 0 && Math.abs(d[i + 2] - 60) <= 3 && d[i] >= 80) n++; return n; }""")
        assert drawn > 200
        # Cloud tracks in plan view: at least one confirmed, its error ellipse drawn (green #8fd694, or the
        # target's amber #f0b429), beside the aircraft's marker.
        page.wait_for_function("/[1-9]\\d* confirmed/.test(document.querySelector('#track-count').textContent)",
                               timeout=30000)
        ellipse = page.evaluate("""() => { const c = document.querySelector('#tracks');
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let n = 0; for (let i = 0; i < d.length; i += 4) {
              const g = Math.abs(d[i] - 143) <= 12 && Math.abs(d[i + 1] - 214) <= 12 && Math.abs(d[i + 2] - 148) <= 12;
              const a = Math.abs(d[i] - 240) <= 12 && Math.abs(d[i + 1] - 180) <= 12 && Math.abs(d[i + 2] - 41) <= 12;
              if (d[i + 3] > 0 && (g || a)) n++; } return n; }""")
        assert ellipse > 20
        assert "altitude above home" in page.inner_text("#vehicle") and "airspeed" in page.inner_text("#vehicle")
        # Without a token the controls are shown disabled (read-only), not live-looking buttons that answer
        # 401 after a click; from the demo's own link they work, and say what they do now.
        assert page.is_disabled("#toggle") and page.is_disabled("#scan")
        page.goto(link)
        page.wait_for_function("document.querySelector('#vehicle').textContent.includes(' m')", timeout=20000)
        page.wait_for_function("!document.querySelector('#toggle').disabled", timeout=10000)
        assert page.inner_text("#toggle") == "Pause diverting" and "diverting: on" in page.inner_text("#diverting-state")
        page.click("#toggle")
        page.wait_for_function("document.querySelector('#control-msg').textContent.includes('/api/guidance: done')",
                               timeout=10000)
        page.wait_for_function("document.querySelector('#toggle').textContent === 'Enable diverting'", timeout=10000)
        assert "paused" in page.inner_text("#diverting-state")
        # A scan asked for is shown as it goes: pending (or at once running), then running or done.
        page.click("#scan")
        page.wait_for_function("""['pending', 'running', 'done'].some((w) =>
            document.querySelector('#scan-state').textContent.includes(w))""", timeout=10000)
        page.click("#toggle")
        page.wait_for_function("document.querySelector('#toggle').textContent === 'Pause diverting'", timeout=10000)
        out = REPO / "artifacts"
        out.mkdir(exist_ok=True)
        page.wait_for_timeout(2500)
        page.screenshot(path=str(out / "dashboard.png"), full_page=True)
        # Readable on a phone held in the field: no sideways scrolling at 390 px.
        phone = browser.new_page(viewport={"width": 390, "height": 844}, device_scale_factor=2)
        phone.goto(url)
        phone.wait_for_function("document.querySelector('#vehicle').textContent.includes(' m')", timeout=20000)
        assert phone.evaluate("document.documentElement.scrollWidth") <= 392
        # The per-tile figures are readable on the phone: a grid of numbers at the page's font size.
        phone.wait_for_function("document.querySelectorAll('#tiles td').length === 16", timeout=20000)
        size = phone.evaluate("parseFloat(getComputedStyle(document.querySelector('#tiles td')).fontSize)")
        assert size >= 14 and page.evaluate("getComputedStyle(document.querySelector('#tiles')).display") == "none"
        # The why of each heading, on a phone too.  The table is redrawn on every message and is empty for a
        # moment each circle while thermalling, so look for a shown reason in one poll, not in two steps.
        phone.wait_for_function("""() => [...document.querySelectorAll('#ranked tbody tr td:nth-child(6)')]
            .some((td) => td.getBoundingClientRect().height > 0 && td.textContent.trim().length > 0
                          && getComputedStyle(td).display !== 'none')""", timeout=20000)
        # Nothing to rank says so instead of showing an empty table (drawn from the last state, without its
        # candidates, within one evaluation so no message can redraw it in between).
        none = phone.evaluate("""() => { render({...lastState, guidance: {...lastState.guidance, candidates: []}});
            const rows = document.querySelectorAll('#ranked tbody tr');
            return rows.length === 1 && rows[0].getBoundingClientRect().height > 0 ? rows[0].textContent : ''; }""")
        assert "no heading to rank" in none and "evidence floor" in none
        # Who holds the vehicle, and a hand-back still owed, are said in the decision line.
        said = phone.evaluate("""() => { render({...lastState, control: {owner: 'thermal_loiter',
            handback_owed: 'lift gone'}}); return document.querySelector('#decision').textContent; }""")
        assert "the vehicle flies thermal_loiter's command" in said and "sending again: lift gone" in said
        phone.screenshot(path=str(out / "dashboard-phone.png"), full_page=True)
        browser.close()
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130          # interrupted (README's exit codes), after the clean shutdown
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert "flight_time_s" in summary and "commands_acked" in summary
