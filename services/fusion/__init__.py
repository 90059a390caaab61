"""Fusion service: Kalman filter of GPS, IMU and compass into usv/nav/fused, and the paper's
confidence rate on usv/nav/cr.
"""
