"""MAVProxy, a real ground station, on the simulator's GCS link: vehicle type, mode names, parameters, mission.

MAVProxy is installed without its GUI dependencies (``pip install --no-deps MAVProxy``, see the README);
the test skips when it is absent.  It is driven through its console (stdin), as a person would type.
"""

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from soarguide.closedloop import DEFAULT_WORLD, free_port, start_sim_vehicle

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install --no-deps MAVProxy)")
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_mavproxy_sees_the_firmware(tmp_path, autopilot):
    gcs_port = free_port(socket.SOCK_DGRAM)
    sim = start_sim_vehicle(DEFAULT_WORLD, 2.0, 1e6, autopilot=autopilot, gcs_port=gcs_port)
    try:
        mode = "RTL"
        script = "\n".join(["", "param fetch", "wp list", f"mode {mode}", "status HEARTBEAT", ""])
        proc = subprocess.Popen([MAVPROXY, f"--master=udpin:127.0.0.1:{gcs_port}", f"--state-basedir={tmp_path}",
                                 "--nowait"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, cwd=tmp_path)
        time.sleep(4.0)                       # heartbeat seen, modules loaded
        for line in script.splitlines():
            proc.stdin.write(line + "\n")
            proc.stdin.flush()
            time.sleep(2.5)
        proc.stdin.write("exit\n")
        proc.stdin.flush()
        try:
            out, _ = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    finally:
        sim.stop()
    assert "Detected vehicle 1:1" in out
    start_mode = "AUTO" if autopilot == "ardupilot" else "MISSION"
    assert f"Mode {start_mode}" in out                     # MAVProxy names the firmware's own mode
    if autopilot == "ardupilot":
        assert f"Mode {mode}" in out and "DO_SET_MODE: ACCEPTED" in out
    else:
        # MAVProxy 1.8.75's own ``mode`` command fails for PX4 before sending anything ("ERROR in command
        # ['RTL']: required argument is not a float", its set_mode_px4 call); the mode change on PX4 is
        # covered by test_emulator with pymavlink.
        assert "ERROR in command ['RTL']" in out or f"Mode {mode}" in out
    from soarguide.sim.emulator.personality import ardupilot_params, px4_params
    expected_params = len(ardupilot_params(50.0, 350.0, 250.0) if autopilot == "ardupilot" else px4_params())
    assert f"Received {expected_params} parameters" in out, out[-3000:]
    parm = (tmp_path / "mav.parm").read_text()
    if autopilot == "ardupilot":
        assert "SOAR_ALT_MIN" in parm and "SOAR_ENABLE" in parm
        assert "Saved 2 waypoints" in out
        assert "16 0 47.3977000000 8.5456000000 488.000000" in out       # home, item 0
    else:
        assert "NAV_LOITER_RAD" in parm and "SOAR_" not in parm
        assert "Saved 1 waypoints" in out
    assert "type : 1" in out and f"autopilot : {3 if autopilot == 'ardupilot' else 12}" in out
