"""Resolving the ``driver`` setting to a driver class.

Order: a built-in name ("sim", "nmea", "gpsd"); ``package.module:Class``; the name of an entry
point in the ``usv.sensors.drivers`` group (a pip-installed plugin:
``[project.entry-points."usv.sensors.drivers"] mydriver = "mypkg.mod:MyDriver"``).
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from services.sensors.drivers.base import Driver

GROUP = "usv.sensors.drivers"
BUILTIN = {
    "sim": "services.sensors.sim.driver:SimDriver",
    "nmea": "services.sensors.drivers.nmea:NmeaDriver",
    "gpsd": "services.sensors.drivers.gpsd:GpsdDriver",
}


def _import(spec: str) -> type:
    module, _, attr = spec.partition(":")
    if not module or not attr:
        raise ValueError(f"driver {spec!r}: expected package.module:Class")
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj  # type: ignore[return-value]


def resolve(name: str) -> type[Driver]:
    """The driver class for ``name``; ValueError with the choices if there is none."""
    if name in BUILTIN:
        cls = _import(BUILTIN[name])
    elif ":" in name:
        try:
            cls = _import(name)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"driver {name!r}: {exc}") from exc
    else:
        eps = {ep.name: ep for ep in entry_points(group=GROUP)}
        if name not in eps:
            raise ValueError(f"unknown driver {name!r}: one of {sorted(BUILTIN)}, an entry point "
                             f"of {GROUP!r} ({sorted(eps) or 'none installed'}), or "
                             "package.module:Class")
        cls = eps[name].load()
    if not (isinstance(cls, type) and issubclass(cls, Driver)):
        raise ValueError(f"driver {name!r} is not a subclass of "
                         "services.sensors.drivers.base.Driver")
    return cls
