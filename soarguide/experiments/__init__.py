"""Flight experiments over the simulated world (``soarguide.sim``).

The soaring-day Monte Carlo (what decides whether vision extends flight):
``day.py`` sky regimes and random days, ``detector_model.py`` the camera and
a detector with measured score distributions, ``guided_flight.py`` one
flight (the emulator's firmware model with the app's own guidance),
``montecarlo.py`` many days, ``sweep.py`` grids of runs, ``cluster.py`` Dask,
``plots.py`` figures.  The air (``soarguide.sim.air``), the airframe
(``soarguide.sim.airframe``) and the worlds (``soarguide.sim.world``,
``soarguide.sim.scenario``) live with the simulated world.

The paper's Table 10 check: ``perception.py`` its idealised camera,
``flight.py`` its model and policies.
"""
