"""Shared library of the USV navigation and guidance system: codec, Zenoh session and bus,
service runtime, settings, geodesy. Every service imports it; it holds none of the paper's math
except the frame conversions that fusion and the planner share."""
