"""Sensor drivers: where the sensors service's messages come from.

``base.py`` is the interface a driver implements; ``registry.py`` turns the ``driver`` setting
into a class (built-ins, the ``usv.sensors.drivers`` entry-point group, or ``module:Class``).
One file per driver: ``nmea.py`` (NMEA 0183 over serial/UDP/TCP/file), ``gpsd.py`` (gpsd JSON);
the simulated vessel lives in services/sensors/sim/.
"""
