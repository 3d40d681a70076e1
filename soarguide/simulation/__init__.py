"""The paper's flight simulation (section 6.2), reproduced and extended.

``scenario.py`` the validated scenario files, ``world.py`` thermals and
clouds, ``perception.py`` what the camera reports, ``flight.py`` the flight
model and guidance strategies (using the live app's SkyMap and Ranker),
``montecarlo.py`` random skies, ``plots.py`` figures.
"""
