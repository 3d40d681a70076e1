"""The house: the service (app, vehicle, web, plugins, detector, sky map, ranking, guidance) stands on its own;
the simulated world (``soarguide.sim``) and the experiments and harness that use it stand beside and above
it, so that each arrow runs one way."""

import subprocess
import sys

SERVICE = ["soarguide.service", "soarguide.app", "soarguide.web", "soarguide.plugins", "soarguide.guidance",
           "soarguide.ranking", "soarguide.skymap", "soarguide.lift", "soarguide.detector", "soarguide.camera",
           "soarguide.pose", "soarguide.vehicle.mavsdk_vehicle", "soarguide.vehicle.command_rules",
           "soarguide.vehicle.authority", "soarguide.vehicle.control", "soarguide.vehicle.journal",
           "soarguide.commands.run"]
SIMULATED = ("soarguide.sim", "soarguide.experiments", "soarguide.closedloop")


def test_the_service_imports_nothing_of_the_simulated_world():
    code = ("import sys\n"
            f"for m in {SERVICE!r}: __import__(m)\n"
            "from soarguide.plugins import load_plugins\n"
            "load_plugins(['cloud_divert', 'thermal_loiter', 'geofence_guard', 'flight_recorder'])\n"
            f"bad = sorted(m for m in sys.modules if m.startswith({SIMULATED!r}))\n"
            "print('SIM:' + ','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "SIM:", out.stdout


def test_the_simulated_world_does_not_reach_up_into_the_experiments_or_the_harness():
    code = ("import sys, pkgutil, importlib, soarguide.sim as s\n"
            "for m in pkgutil.walk_packages(s.__path__, 'soarguide.sim.'): importlib.import_module(m.name)\n"
            "bad = sorted(m for m in sys.modules if m.startswith(('soarguide.experiments', 'soarguide.closedloop',"
            " 'soarguide.app', 'soarguide.service', 'soarguide.web')))\n"
            "print('UP:' + ','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "UP:", out.stdout
