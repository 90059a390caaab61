"""Sensors service: GPS, IMU and compass on usv/sensors/* (a simulated vessel by default; NMEA 0183
and gpsd drivers by configuration).
"""
