"""The TOML reader both config dialects use: mavlift's scenario and mission files (``mavlift.config``) and the
emulator's own file (``sim_plant.config``).

A file is read table by table through :class:`Table`, which is told the table's keys and their defaults up
front (the one place the defaults live; units are in the key names, ``_s``, ``_deg``, ``_n``...). So an
unknown key is an error that names the key it was probably meant to be (``did you mean m3?``), a missing
key names the unknown key found instead, and a bad choice names the nearest valid one.

Errors are typed: a dataclass refuses a value with :class:`mavlift.errors.FieldError` (its field and the
problem), and the reader re-raises it as :class:`ConfigError` carrying the file, the ``table.key`` path and
the problem, whose ``str()`` is the one line the CLI prints: ``FILE: TABLE.KEY: problem``.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any, TypeVar

from mavlift.errors import FieldError, MavliftError

__all__ = ["REQUIRED", "ConfigError", "Table", "build", "defaults_of", "did_you_mean", "key_file", "read_toml"]

T = TypeVar("T")


class _Required:
    """The default of a key that has none: the file must give it."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


class ConfigError(MavliftError, ValueError):
    """A bad config file. ``file``: the file (None when the value came from elsewhere, e.g. the command line);
    ``field``: the ``table.key`` path ("" for the file as a whole); ``problem``: what is wrong.
    ``str()`` is one line: ``FILE: FIELD: problem``."""

    def __init__(self, problem: str, *, file: str | None = None, field: str = "") -> None:
        self.file = file
        self.field = field
        self.problem = problem
        super().__init__(": ".join(p for p in (file, field, problem) if p))

    def __reduce__(self) -> tuple[Any, ...]:
        return _config_error, (self.problem, self.file, self.field)


def _config_error(problem: str, file: str | None, field: str) -> ConfigError:
    return ConfigError(problem, file=file, field=field)


def did_you_mean(name: str, candidates: Iterable[str]) -> str | None:
    """The candidate ``name`` was most probably meant to be (a typo, a renamed key), or None."""
    # Case does not count (TOML keys are lower case, PX4 parameter names upper case).
    by_lower = {c.lower(): c for c in candidates if isinstance(c, str)}
    close = difflib.get_close_matches(name.lower(), list(by_lower), n=1, cutoff=0.6)
    return by_lower[close[0]] if close else None


def defaults_of(cls: type) -> dict[str, Any]:
    """A dataclass's fields and their defaults (REQUIRED where it has none): a table's keys taken from the
    dataclass that holds them, so its defaults stay in one place."""
    out: dict[str, Any] = {}
    for f in fields(cls):
        if f.default is not MISSING:
            out[f.name] = f.default
        elif f.default_factory is not MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = REQUIRED
    return out


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float)


class Table:
    """One TOML table read key by key.

    ``keys``: every key the table may hold, each with its default (REQUIRED: none); None for a table whose
    keys are data (PX4 parameter names, stream names), checked by whoever reads them. The table remembers
    what it consumed, so :meth:`done` refuses a key nobody read."""

    def __init__(self, data: Any, path: str, src: str, keys: Mapping[str, Any] | None = None) -> None:
        if not isinstance(data, dict):
            raise ConfigError("must be a table", file=src, field=path)
        self.data = data
        self.path = path
        self.src = src
        self.keys = dict(keys) if keys is not None else None
        self.used: set[str] = set()

    def name(self, key: str) -> str:
        """``key``'s path in the file (``table.key``)."""
        return f"{self.path}.{key}" if self.path else key

    def err(self, key: str, problem: str) -> ConfigError:
        return ConfigError(problem, file=self.src, field=self.name(key))

    def table_err(self, problem: str) -> ConfigError:
        """An error of the table as a whole (two keys that exclude each other, a dataclass's own rule)."""
        return ConfigError(problem, file=self.src, field=self.path)

    def _unknown(self) -> list[str]:
        known = set(self.keys or ()) | self.used
        return [k for k in self.data if k not in known]

    def missing(self, key: str, what: str = "missing") -> ConfigError:
        """``key`` is required and absent; if an unknown key looks like it (``m_3`` for ``m3``), name it."""
        if self.keys is not None:
            typo = did_you_mean(key, self._unknown())
            if typo is not None:
                return self.err(key, f"{what} (found unknown key {typo}: did you mean {key}?)")
        return self.err(key, what)

    def has(self, key: str) -> bool:
        return key in self.data

    def default(self, key: str) -> Any:
        """``key``'s declared default (REQUIRED if it has none or the table declares no keys)."""
        return self.keys.get(key, REQUIRED) if self.keys is not None else REQUIRED

    def raw(self, key: str, default: Any = ...) -> Any:
        """``key``'s value as parsed; absent: ``default``, else the declared default, else a missing error."""
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        d = self.default(key) if default is ... else default
        if d is REQUIRED:
            raise self.missing(key)
        return d

    def number(self, key: str, default: Any = ..., *, positive: bool = False) -> float:
        v = self.raw(key, default)
        if not _is_number(v):
            raise self.err(key, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(key, f"must be finite, got {v!r}")
        if positive and v <= 0:
            raise self.err(key, f"must be positive, got {v!r}")
        return v

    def numbers(self, key: str, n: int, default: Any = ...) -> list[float]:
        v = self.raw(key, default)
        if not isinstance(v, list | tuple) or len(v) != n:
            raise self.err(key, f"must be a list of {n} numbers, got {v!r}")
        out = []
        for i, x in enumerate(v):
            if not _is_number(x) or not math.isfinite(float(x)):
                raise self.err(f"{key}[{i}]", f"must be a finite number, got {x!r}")
            out.append(float(x))
        return out

    def integer(self, key: str, default: Any = ...) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"must be an integer, got {v!r}")
        return v

    def boolean(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.err(key, f"must be true or false, got {v!r}")
        return v

    def text(self, key: str, default: Any = ...) -> str:
        """A non-empty string."""
        v = self.raw(key, default)
        if not isinstance(v, str) or not v:
            raise self.err(key, f"must be a non-empty string, got {v!r}")
        return v

    def string(self, key: str, choices: Iterable[str], default: Any = ...) -> str:
        """One of ``choices``; a near miss names the choice it was probably meant to be."""
        choices = tuple(choices)
        v = self.raw(key, default)
        if v not in choices:
            hint = did_you_mean(v, choices) if isinstance(v, str) else None
            near = f" (did you mean {hint!r}?)" if hint else ""
            raise self.err(key, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}{near}")
        return str(v)

    def sub(self, key: str, keys: Mapping[str, Any] | None = None, *, optional: bool = False) -> Table | None:
        """The sub-table ``key`` (None if absent and ``optional``) with its own ``keys``."""
        self.used.add(key)
        if key not in self.data:
            if optional:
                return None
            raise self.missing(key, "missing table")
        return Table(self.data[key], self.name(key), self.src, keys)

    def sub_or_empty(self, key: str, keys: Mapping[str, Any] | None = None) -> Table:
        """The sub-table ``key``, or an empty one (every key at its default) when the file has none."""
        t = self.sub(key, keys, optional=True)
        return t if t is not None else Table({}, self.name(key), self.src, keys)

    def done(self) -> None:
        """Refuse a key nobody read: name the declared key it most probably was meant to be."""
        extra = sorted(set(self.data) - self.used, key=str)
        if not extra:
            return
        key = extra[0]
        if self.keys is None:
            raise self.err(key, "unknown key (typo?)")
        unset = [k for k in self.keys if k not in self.data]
        hint = did_you_mean(key, unset) or did_you_mean(key, self.keys)
        if hint is not None:
            raise self.err(key, f"unknown key (did you mean {hint}?)")
        raise self.err(key, f"unknown key (typo?; known keys: {', '.join(self.keys)})")


def build(t: Table, fn: Callable[..., T], *, rename: Mapping[str, str] | None = None, **kw: Any) -> T:
    """``fn(**kw)`` (a validated dataclass); its :class:`FieldError` becomes ``FILE: TABLE.KEY: problem``.

    ``rename``: the dataclass's field name -> the file's key, where they differ (``hover_thrust_norm`` is read
    from ``hover_thrust``). Any other ValueError is the table's."""
    try:
        return fn(**kw)
    except FieldError as exc:
        key = exc.key
        base, _, index = key.partition("[")
        if rename and base in rename:
            key = rename[base] + (f"[{index}" if index else "")
        raise t.err(key, exc.problem) from None
    except ValueError as exc:
        raise t.table_err(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict; ConfigError (one line, naming the file) if it is missing, unreadable or not TOML."""
    src = str(path)
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("file not found", file=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read: {exc}", file=src) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", file=src) from None


def key_file(t: Table, field: str, name: str, base: Path) -> tuple[str, bytes]:
    """A signing key file named in ``t[field]`` (``~`` expanded, relative to ``base``, the config file's folder):
    its path and the key read from it; a bad file is the field's error."""
    from mavlift.link.signing import SigningKeyError, read_key_file

    p = Path(name).expanduser()
    p = p if p.is_absolute() else base / p
    try:
        return str(p), read_key_file(p)
    except SigningKeyError as exc:
        raise t.err(field, str(exc)) from None


#: The ``[plant]`` key that picks the plant, in a scenario and in an emulator file alike; ``model`` is its old
#: spelling in emulator files, still read (``plant_kind_of``).
PLANT_KIND_KEY = "kind"
PLANT_KIND_OLD_KEY = "model"


def plant_kind_of(plant: Any, where: str = "") -> tuple[Any, str | None]:
    """The plant a ``[plant]`` table picks (``kind``, e.g. "3d"; None if it names none) and, where it is spelt
    with the old key ``model``, the one-line deprecation note to show. Both keys at once: ``ValueError``, one
    line. ``where``: the file, for the messages."""
    if not isinstance(plant, Mapping):
        return None, None
    pre = f"{where}: " if where else ""
    if PLANT_KIND_OLD_KEY not in plant:
        return plant.get(PLANT_KIND_KEY), None
    old = plant[PLANT_KIND_OLD_KEY]
    if PLANT_KIND_KEY in plant:
        raise ValueError(f"{pre}plant.{PLANT_KIND_OLD_KEY}: the old name of plant.{PLANT_KIND_KEY}; give only "
                         f"{PLANT_KIND_KEY}")  # fmt: skip
    value = f'"{old}"' if isinstance(old, str) else repr(old)
    note = (f"{pre}plant.{PLANT_KIND_OLD_KEY} is deprecated: write {PLANT_KIND_KEY} = {value} (the same key in "
            "scenarios and emulator files)")  # fmt: skip
    return old, note
