"""``soarguide sim-camera``: the simulated camera follows a MAVLink vehicle it does not own (a SITL's second
output), here the emulator's ground-station link standing in for the SITL."""

import asyncio
import json
import socket
import subprocess
import sys
import time

import pytest

from soarguide.closedloop import DEFAULT_WORLD, free_port, start_sim_vehicle
from soarguide.framelink import read_frame


async def _frames(port: int, n: int, timeout: float) -> list:
    reader, writer = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", port), timeout)
    try:
        return [await asyncio.wait_for(read_frame(reader), timeout) for _ in range(n)]
    finally:
        writer.close()


def _ready(proc: subprocess.Popen, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError("sim-camera never said it was ready")


@pytest.mark.parametrize("autopilot", ["ardupilot"])     # HOME_POSITION only on request: the harder case
def test_the_camera_follows_the_vehicles_own_telemetry(autopilot):
    telemetry_port = free_port(socket.SOCK_DGRAM)
    sim = start_sim_vehicle(DEFAULT_WORLD, 10.0, 2000.0, autopilot=autopilot, gcs_port=telemetry_port)
    frame_port = free_port()
    cam = subprocess.Popen([sys.executable, "-m", "soarguide", "sim-camera", "--mavlink",
                            f"udpin:127.0.0.1:{telemetry_port}", "--frame-port", str(frame_port)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _ready(cam, 60)["event"] == "ready"
        # Release the glider (it waits for a client of its own camera), then read the follower's frames.
        asyncio.run(_frames(sim.frame_port, 1, 30))
        first = asyncio.run(_frames(frame_port, 1, 60))[0]
        time.sleep(2.0)                                          # 20 simulated seconds of glide
        later = asyncio.run(_frames(frame_port, 1, 30))[0]
    finally:
        cam.terminate()
        out, err = cam.communicate(timeout=30)
        sim.stop()
    assert first.image.ndim == 3 and first.image.shape[2] == 3
    assert 150.0 < first.header["alt_m"] < 300.0                 # above home, as the vehicle reports it
    moved = ((later.header["north_m"] - first.header["north_m"]) ** 2 +
             (later.header["east_m"] - first.header["east_m"]) ** 2) ** 0.5
    assert 100.0 < moved < 1500.0                                # it follows the glide (about 15-25 m/s)
    assert cam.returncode == 0 and json.loads(out.strip().splitlines()[-1])["home"] is not None


def test_a_taken_frame_port_is_one_line_and_exit_2():
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "soarguide", "sim-camera", "--frame-port", str(port)],
                             capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [out.stderr.strip()] and "--frame-port" in out.stderr
