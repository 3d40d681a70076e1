"""Flight simulation.

The soaring-day Monte Carlo (what decides whether vision extends flight):
``day.py`` sky regimes and random days, ``atmosphere.py`` Allen's updrafts,
lean, drift and cloud life cycles, ``airframe.py`` the ArduSoar speed
polar, ``detector_model.py`` the camera and a detector with measured score
distributions, ``guided_flight.py`` one flight (the emulator's firmware
model with the app's own guidance), ``montecarlo.py`` many days,
``sweep.py`` grids of runs, ``cluster.py`` Dask, ``plots.py`` figures.

The paper's Table 10 check: ``scenario.py`` its scenario files,
``world.py`` thermals and clouds, ``perception.py`` its idealised camera,
``flight.py`` its model and policies.
"""
