"""Every row of the README's exit-code table, on the commands a user meets first.

0 done (SIGTERM to a service included); 1 the run failed; 2 bad input, one line naming it; 130 interrupted
(Ctrl-C), after the same clean shutdown, with one line saying what the aircraft was left doing.
"""

import signal
import socket
import subprocess
import sys
import time

import pytest

from soarguide.closedloop import free_port

SOARGUIDE = [sys.executable, "-m", "soarguide"]


def one_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line, got {lines}"
    return lines[0]


def test_0_done(samples_dir):
    out = subprocess.run(SOARGUIDE + ["detect", str(samples_dir / "clear.jpg")], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stderr == ""


def test_1_the_run_failed_no_autopilot_heard():
    url = f"udpin://0.0.0.0:{free_port(socket.SOCK_DGRAM)}"
    out = subprocess.run(SOARGUIDE + ["run", "--no-web", "--set", f"vehicle.url='{url}'", "--set",
                                      "vehicle.connect_timeout_s=1.0"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and "no autopilot heard" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("argv, says", [
    (["detect", "missing.jpg"], "missing.jpg: no such file or folder"),
    (["detect", "--set", "detector.method='nope'", "x.jpg"], "detector.method"),
    (["sim-vehicle", "--speedup", "0"], "--speedup"),
])
def test_2_bad_input_is_one_line(argv, says):
    out = subprocess.run(SOARGUIDE + argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and says in one_line(out.stderr)


def test_2_a_missing_file_among_good_ones_keeps_the_good_results(samples_dir):
    out = subprocess.run(SOARGUIDE + ["detect", str(samples_dir / "clear.jpg"), "missing.jpg"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and "clear.jpg" in out.stdout and "missing.jpg" in one_line(out.stderr)


@pytest.mark.parametrize("argv, says", [
    (["run", "--set", "vehicle.connect_timeout_s=60"], "web.port"),     # before connecting: no 60 s wait
    (["sim-vehicle", "--frame-port", "{port}"], "--frame-port"),
])
def test_2_a_port_taken_is_one_line_naming_the_setting(argv, says):
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        argv = [a.replace("{port}", str(port)) for a in argv] + ([] if "{port}" in " ".join(argv)
                                                               else ["--set", f"web.port={port}"])
        t0 = time.monotonic()
        out = subprocess.run(SOARGUIDE + argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and says in one_line(out.stderr) and "Traceback" not in out.stderr
    assert time.monotonic() - t0 < 30


def test_130_interrupted_while_connecting():
    url = f"udpin://0.0.0.0:{free_port(socket.SOCK_DGRAM)}"
    proc = subprocess.Popen(SOARGUIDE + ["run", "--no-web", "--set", f"vehicle.url='{url}'", "--set",
                                         "vehicle.connect_timeout_s=120"], stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130
    lines = [line for line in err.strip().splitlines() if "interrupted" in line]
    assert lines and "Traceback" not in err


def test_130_ctrl_c_on_the_demo_hands_back_first_and_says_so(tmp_path):
    """Ctrl-C goes to the terminal's whole process group: the simulated aircraft must outlive it until the
    demo has handed back (it lives in its own session), and the demo says what it left the aircraft doing."""
    port = free_port()
    proc = subprocess.Popen(SOARGUIDE + ["demo", "--speedup", "15", "--set", f"web.port={port}", "--set",
                                         f"app.recorder_path='{tmp_path / 'r.jsonl'}'"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        line = ""
        while time.monotonic() < deadline and "dashboard at" not in line:
            line = proc.stdout.readline()
        assert "dashboard at" in line
        time.sleep(8.0)                                   # two simulated minutes: a divert is under way
        import os
        os.killpg(proc.pid, signal.SIGINT)                # as a terminal's Ctrl-C does
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    last = [line for line in err.splitlines() if line.startswith("soarguide: interrupted")]
    assert last, err[-600:]
    assert "not taken" not in last[0] and "could NOT" not in last[0]
    assert "given_up" not in err
