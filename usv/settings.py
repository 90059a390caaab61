"""Settings: defaults in code (a dataclass), overridden by a TOML file, then the environment,
then command-line flags. Every service describes its settings once, as a dataclass whose field
comments are the documentation; this module turns it into flags and reads the layers.

File: a TOML table named after the service (``[fusion]``), so one file can configure a whole
vessel (a scenario); a ``[vessel]`` table sets a field of that name in every service that has it
(e.g. ``chart``), below the service's own table. Environment: ``USV_VESSEL_<FIELD>``, then
``USV_<SECTION>_<FIELD>``, e.g. ``USV_FUSION_GATE_SIGMA=4``. Flags: ``--gate-sigma 4``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
import os
import tomllib
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from usv import paths

T = TypeVar("T")
SHARED = "vessel"  # the table and env prefix that apply to every service
# the services a vessel settings file has a table for (usv up starts them in this order:
# consumers first, so nothing is missed)
SERVICES = ("monitor", "planner", "fusion", "sensors")


def _base_type(tp: Any) -> tuple[Any, bool]:
    """(inner type, optional) for ``X | None`` annotations."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0], True
    return tp, False


def _convert(tp: Any, raw: Any, what: str, from_file: bool = False) -> Any:
    """``raw`` as ``tp``: a flag's or an environment variable's text is read ("5", "yes"); a
    settings file's value (``from_file``) is typed TOML, so only a string setting takes a
    string there (and an optional one "none": TOML has no null)."""
    tp, optional = _base_type(tp)
    if raw is None or (optional and isinstance(raw, str) and raw.lower() in ("", "none", "null")):
        if optional:
            return None
        raise ValueError(f"{what}: a value is required")
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        (inner, *_) = typing.get_args(tp) or (str,)
        if isinstance(raw, dict):
            raise ValueError(f"{what}: expected a list, got a table: {raw!r}")
        items = (raw if isinstance(raw, (list, tuple)) else
                 [s for s in raw.split(",") if s] if isinstance(raw, str) else [raw])
        vals = [_convert(inner, v.strip() if isinstance(v, str) else v, what, from_file)
                for v in items]
        return tuple(vals) if origin is tuple else vals
    if tp is bool:
        if isinstance(raw, bool):
            return raw
        # TOML has true and false: a 1, a table or (in a file) "no" is a mistake
        if not isinstance(raw, str) or from_file:
            raise ValueError(f"{what}: not a boolean (true or false): {raw!r}")
        s = raw.strip().lower()
        if s in ("1", "true", "yes", "on"):
            return True
        if s in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{what}: not a boolean: {raw!r}")
    if tp in (int, float, str) and (from_file or not isinstance(raw, str)) \
            and not typed(tp, raw):
        # a settings file's value is typed: a cast would make 2.7 an int 2, true a 1.0, a
        # table a str, "5" a 5
        raise ValueError(f"{what}: expected {'a string' if tp is str else 'a number'}"
                         f"{' (whole)' if tp is int else ''}, got {raw!r}")
    try:
        return tp(raw)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: cannot read {raw!r} as {getattr(tp, '__name__', tp)}") from None


def typed(tp: type, raw: object) -> bool:
    """Whether a TOML (or JSON) value is one of ``tp`` (bool, int, float, str) as written, with
    no cast: a number for a float, a whole number for an int (64.0 is 64), never a bool for
    either, only true/false for a bool, only a string for str ("no" is not false, "5" not 5)."""
    if tp in (bool, str):
        return isinstance(raw, tp)
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        return False
    return tp is float or isinstance(raw, int) or raw.is_integer()


def unknown_keys(table: Mapping[str, Any], known: Iterable[str], *,
                 hyphens: bool = True) -> list[str]:
    """The keys of ``table`` not in ``known``, sorted. A settings key may be written with
    hyphens, as its flag is (gps-noise-m is gps_noise_m); ``hyphens=False`` for tables whose
    keys have no flag (a degradation episode's), where gps-noise-m is just unknown."""
    known = set(known)
    return sorted(k for k in table if (k.replace("-", "_") if hyphens else k) not in known)


def file_only(tp: Any) -> bool:
    """A table or a list of tables (e.g. driver_options, degradation): TOML can write it, a flag
    or an environment variable cannot."""
    tp, _ = _base_type(tp)
    origin = typing.get_origin(tp) or tp
    if origin is dict:
        return True
    if origin in (list, tuple):
        (inner, *_) = typing.get_args(tp) or (str,)
        return (typing.get_origin(inner) or inner) is dict
    return False


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def settings_path(path: str | os.PathLike) -> Path:
    """Where a settings file is: from the working directory, else the repository root (as
    charts and scenarios, ``usv.paths``), so ``--scenario scenarios/plymouth.toml`` works
    from anywhere; a file found in neither is named as given."""
    p = paths.resolve(path)
    return p if p.exists() else Path(path)


def read_file(path: str | os.PathLike | None, section: str) -> dict[str, Any]:
    if not path:
        return {}
    data = tomllib.loads(settings_path(path).read_text())
    table = data.get(section, {})
    if not isinstance(table, dict):
        raise ValueError(f"{path}: [{section}] must be a table")
    return table


def load(cls: type[T], section: str, *, file: str | os.PathLike | None = None,
         env: Mapping[str, str] | None = None, flags: Mapping[str, Any] | None = None) -> T:
    """Build ``cls`` from its defaults, then ``file``'s [section], env, then ``flags``."""
    env = os.environ if env is None else env
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for k, v in read_file(file, SHARED).items():
        key = k.replace("-", "_")
        if key in names:
            values[key] = _convert(hints[key], v, f"{file} [{SHARED}] {k}", from_file=True)
    own = read_file(file, section)
    if bad := unknown_keys(own, names):
        raise ValueError(f"{file}: [{section}] has no setting {', '.join(map(repr, bad))}")
    for k, v in own.items():
        key = k.replace("-", "_")
        values[key] = _convert(hints[key], v, f"{file} [{section}] {k}", from_file=True)
    for prefix in (f"USV_{SHARED.upper()}_", f"USV_{section.upper()}_"):
        for name in names:
            raw = env.get(prefix + name.upper())
            if raw is not None and file_only(hints[name]):
                raise ValueError(f"{prefix + name.upper()}: {name} is a table: settings file "
                                 "only")
            if raw is not None:
                values[name] = _convert(hints[name], raw, prefix + name.upper())
    # a misspelt variable (USV_SENSORS_NMEA_SORCE in compose) was ignored, the default used in
    # silence; refused as an unknown key of the file is. Not [vessel]'s: every service reads it
    prefix = f"USV_{section.upper()}_"
    read = {prefix + n.upper() for n in names}  # exactly what is read above: USV_X_driver is not
    if bad := sorted(k for k in env if k.startswith(prefix) and k not in read):
        raise ValueError(f"{', '.join(bad)}: {section} has no such setting")
    flags = flags or {}
    if bad := sorted(set(flags) - names):  # as a misspelt key of the file or env: not ignored
        raise ValueError(f"{', '.join(bad)}: {section} has no such setting")
    for name, v in flags.items():
        if v is not None:
            values[name] = _convert(hints[name], v, f"--{name.replace('_', '-')}")
    return cls(**values)


# rule: (holds?, what a value must be, its type: numpy's too); NaN fails every rule
_RULES: dict[str, tuple[Callable[[Any], bool], str, type]] = {
    "positive": (lambda v: math.isfinite(v) and v > 0, "a positive number", numbers.Real),
    "non-negative": (lambda v: math.isfinite(v) and v >= 0, "a number >= 0", numbers.Real),
    "finite": (math.isfinite, "a finite number", numbers.Real),
    "count": (lambda v: v >= 1, "an integer >= 1", numbers.Integral),
    "whole": (lambda v: v >= 0, "an integer >= 0", numbers.Integral),
}


def check(name: str, v: object, rule: str, note: str = "") -> None:
    """``ValueError`` "``name`` must be <what ``rule`` says>[ (``note``)], got ``v``" unless
    ``v`` keeps ``rule`` ("positive", "non-negative", "finite": numbers; "count", "whole":
    integers >= 1, >= 0); a bool or a string is never a number (true is not 1, "10" not 10)."""
    ok, what, kind = _RULES[rule]
    if isinstance(v, bool) or not isinstance(v, kind) or not ok(v):
        raise ValueError(f"{name} must be {what}{f' ({note})' if note else ''}, got {v!r}")


def check_in(name: str, v: object, lo: float, hi: float, *, low_open: bool = False,
             note: str = "") -> None:
    """``ValueError`` unless ``v`` is a number in [lo, hi] ((lo, hi] with ``low_open``), as
    ``check``."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (
            (lo < v if low_open else lo <= v) and v <= hi):
        raise ValueError(f"{name} must be in {'(' if low_open else '['}{lo:g}, {hi:g}]"
                         f"{f' ({note})' if note else ''}, got {v!r}")


def require(obj: object, rule: str, names: Sequence[str]) -> None:
    """``check`` each of ``names`` (fields of ``obj``) against ``rule``; None passes (an
    optional setting left unset). For a settings class's ``__post_init__``: a value out of
    range is refused at start, not met as a NaN or a crash in the loop."""
    for name in names:
        if (v := getattr(obj, name)) is not None:
            check(name, v, rule)


def require_in(obj: object, names: Sequence[str], lo: float, hi: float, *,
               low_open: bool = False) -> None:
    """``check_in`` each of ``names``; None passes, as in ``require``."""
    for name in names:
        if (v := getattr(obj, name)) is not None:
            check_in(name, v, lo, hi, low_open=low_open)


def unknown_vessel_keys(path: str | os.PathLike, classes: Sequence[type]) -> list[str]:
    """Keys of the file's [vessel] table that no settings class of ``classes`` has: a service
    only takes the [vessel] keys it knows, so a typo there would otherwise pass unnoticed."""
    return unknown_keys(read_file(path, SHARED),
                        (f.name for cls in classes for f in dataclasses.fields(cls)))


def _default_help(f: dataclasses.Field, resolved: object) -> str:
    """The flag's help: its default, and for a field left None in code that ``__post_init__``
    fills in from other settings (a profile), what it becomes with those at their defaults,
    rather than a bare "None" that is never the value used."""
    default = f.default if f.default is not dataclasses.MISSING else (
        f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
    value = getattr(resolved, f.name, None)
    if default is None and value is not None:
        return f"default: {value} (from other settings' defaults, e.g. a profile)"
    return f"default: {default}"


def add_flags(parser: argparse.ArgumentParser, cls: type) -> None:
    """One ``--field-name`` flag per field of ``cls``; all default to None (= not given)."""
    group = parser.add_argument_group(f"{cls.__name__} (file, then USV_* environment, then flags)")
    hints = _hints(cls)
    try:
        resolved: object = cls()  # the defaults as __post_init__ completes them
    except (TypeError, ValueError):  # a field without a default: the declared defaults alone
        resolved = None
    for f in dataclasses.fields(cls):
        if file_only(hints[f.name]):
            continue
        group.add_argument(f"--{f.name.replace('_', '-')}", dest=f"s_{f.name}", default=None,
                           metavar="V", help=_default_help(f, resolved))


def flags_of(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    return {f.name: getattr(args, f"s_{f.name}", None) for f in dataclasses.fields(cls)}
