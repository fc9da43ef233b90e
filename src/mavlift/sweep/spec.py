"""The sweep file: a base config, a target, axes of values and how they combine; read once into frozen values.

A sweep file (``configs/sweep_example.toml``, docs/sweep.md)::

    [sweep]
    base = "px4_payload.toml"    # the scenario / mission config every run starts from (a shipped name works)
    target = "emulator-3d"       # offline | emulator | emulator-3d | px4-sih | px4-3d
    mode = "cross"               # cross (every combination) | list (the axes zipped) | random (samples draws)
    repeats = 1                  # each combination flown this many times

    [axes]
    law = ["energy", "pd"]
    "params.m3" = [0.4, 0.6]     # the controller's model ([params]); "plant.m3": the plant's own
    "faults.latency_s" = [0.0, 0.02]

An axis is named by where its value goes: a ``table.key`` path into the base config (``params.m3``,
``plant.wind_enu_m_s``, ``gains.energy.k_p``, ``mission.rate_hz``), ``emulator.TABLE.KEY`` into the emulator's
file, or one of the short names: ``law`` (``mission.law``; offline: the law simulated), ``faults.loss`` /
``faults.latency_s`` / ``faults.jitter_s`` / ``faults.duplicate`` / ``faults.reorder`` (the emulator's link
faults, both directions), ``faults.KEY`` (any other key of the emulator's ``[faults]``), ``wind`` (the 3-D plant's
``plant.wind_enu_m_s`` [m/s], the paper emulator's ``emulator.plant.wind_force_n`` [N]) and ``seed`` (the 3-D
plant's noise and gusts, the emulator's faults and swing sensor).

Every run's config is built and read by the config reader while the file is read, so a value the reader refuses
is an error of the sweep file, one line: ``SPEC: axes.params.m3[1]: m3 must be positive, got -0.1``.

A run's id is a hash of its target, base and values (and repeat): the same run has the same id in every
expansion, so ``--resume`` finds it in the store.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavlift.config.files import REQUIRED, ConfigError, Table, read_toml
from mavlift.errors import FieldError
from mavlift.sweep.targets import BOTH_WAY_FAULTS, EMULATOR_TARGETS, PLANT3D_TARGETS, PX4_TARGETS, TARGETS

__all__ = [
    "MODES",
    "TARGETS",
    "Axis",
    "Run",
    "SweepSpec",
    "expand",
    "load_sweep_spec",
    "run_id",
]

#: Where the runs fly: the offline 7-DOF simulation, the bundled emulator on the paper's plant or the 3-D plant
#: (lockstep), PX4 SITL with SIH, PX4 SITL on the 3-D plant.
#: How the axes combine: every combination, the axes zipped (all of one length), or ``samples`` random draws.
MODES: tuple[str, ...] = ("cross", "list", "random")
#: The base config's tables an axis may set (the scenario reader's, ``mavlift.config.ROOT_KEYS``).
SCENARIO_TABLES: frozenset[str] = frozenset(
    {"params", "nominal", "plant", "gains", "mission", "target", "start", "sim", "limits"}
)
#: The emulator's other ``[faults]`` keys (configs/emulator.toml).
OTHER_FAULTS: frozenset[str] = frozenset(
    {f"{b}_{d}" for b in ("loss", "duplicate", "reorder") for d in ("down", "up")}
    | {f"{b}_{d}_s" for b in ("latency", "jitter") for d in ("down", "up")}
    | {"jitter_dist", "duplicate_delay_s", "reorder_delay_s", "freeze_vehicles", "freeze_mode",
       "swing_sensor_stopped", "seed"}
)  # fmt: skip

SWEEP_KEYS: dict[str, Any] = {
    "base": REQUIRED,  # the scenario / mission config (relative to the sweep file, or a shipped name)
    "target": REQUIRED,  # TARGETS
    "name": None,  # default: the sweep file's stem
    "emulator": None,  # emulator targets: the emulator's settings file (default: none / emulator_3d.toml)
    "fast_emulator": False,  # the emulator's fast [fidelity] switches (docs/emulator.md "Fidelity")
    "px4_build": "",  # PX4 targets: the build folder ("": $MAVLIFT_PX4_BUILD)
    "mode": "cross",  # MODES
    "samples": 0,  # random: how many draws
    "seed": 0,  # random: the draws' seed
    "repeats": 1,  # each combination this many times
    "timeout_s": 600.0,  # one run's wall-time limit [s]: stopped (its process group) and retried
    "retries": 2,  # attempts after the first, for a run that timed out, crashed or lost its worker
    "chunk": 0,  # offline: runs per task (0: chosen so that each worker gets about 4 tasks)
}


@dataclass(frozen=True)
class Axis:
    """One axis: its ``name`` as written in the file, and either ``values`` (a list: every value, or in random
    mode one drawn uniformly) or a range ``low``..``high`` (random mode only: a uniform draw)."""

    name: str
    values: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None

    def __post_init__(self) -> None:
        if self.low is None and not self.values:
            raise FieldError("axes", self.name, "must give at least one value")
        if self.low is not None and (self.high is None or not self.low < self.high):
            raise FieldError("axes", self.name, f"low must be below high, got {self.low!r}..{self.high!r}")

    @property
    def is_range(self) -> bool:
        return self.low is not None

    @property
    def column(self) -> str:
        """The store's column for this axis (``params.m3`` -> ``ax_params_m3``)."""
        return axis_column(self.name)


def axis_column(name: str) -> str:
    return "ax_" + re.sub(r"\W", "_", name)


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its ``values`` (axis name -> value, in the file's order; ``repeat`` when the sweep
    repeats) and its stable ``run_id``."""

    run_id: str
    values: Mapping[str, Any]
    repeat: int = 0

    def label(self) -> str:
        return ", ".join(f"{k}={_short(v)}" for k, v in self.values.items())


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | tuple):
        return "[" + ",".join(_short(x) for x in v) + "]"
    return str(v)


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file as read (module docstring). Paths are resolved; ``base_doc`` is the base config as parsed."""

    source: str
    name: str
    base: Path
    target: str
    axes: tuple[Axis, ...]
    mode: str = "cross"
    samples: int = 0
    seed: int = 0
    repeats: int = 1
    timeout_s: float = 600.0
    retries: int = 2
    chunk: int = 0
    emulator: Path | None = None
    fast_emulator: bool = False
    px4_build: str = ""
    base_doc: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.target not in TARGETS:
            raise FieldError("sweep", "target", f"must be one of {', '.join(TARGETS)}, got {self.target!r}")
        if self.mode not in MODES:
            raise FieldError("sweep", "mode", f"must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.repeats < 1:
            raise FieldError("sweep", "repeats", f"must be at least 1, got {self.repeats}")
        if self.mode == "random" and self.samples < 1:
            raise FieldError("sweep", "samples", f"random mode needs samples >= 1, got {self.samples}")
        if self.mode != "random" and self.samples:
            raise FieldError("sweep", "samples", f'only for mode = "random" (mode is {self.mode!r})')
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise FieldError("sweep", "timeout_s", f"must be a positive number of seconds, got {self.timeout_s!r}")
        if not 0 <= self.retries <= 10:
            raise FieldError("sweep", "retries", f"must be in 0..10, got {self.retries}")
        if self.chunk < 0:
            raise FieldError("sweep", "chunk", f"must be 0 (automatic) or more, got {self.chunk}")
        if self.seed < 0:
            raise FieldError("sweep", "seed", f"must be a non-negative integer, got {self.seed}")

    @property
    def is_px4(self) -> bool:
        return self.target in PX4_TARGETS

    @property
    def is_offline(self) -> bool:
        return self.target == "offline"

    def runs(self) -> list[Run]:
        return expand(self)


def run_id(target: str, base: str, values: Mapping[str, Any], repeat: int) -> str:
    """A run's stable id: 12 hex digits of a hash of what it flies (the same values give the same id)."""
    key = json.dumps({"target": target, "base": base, "values": dict(values), "repeat": repeat}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()[:12]


def _combinations(spec: SweepSpec) -> list[dict[str, Any]]:
    names = [a.name for a in spec.axes]
    if not spec.axes:
        return [{}]
    if spec.mode == "cross":
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*(a.values for a in spec.axes))]
    if spec.mode == "list":
        return [dict(zip(names, combo, strict=True)) for combo in zip(*(a.values for a in spec.axes), strict=True)]
    rng = np.random.default_rng(spec.seed)
    out = []
    for _ in range(spec.samples):
        row: dict[str, Any] = {}
        for a in spec.axes:
            if a.is_range:
                assert a.low is not None and a.high is not None
                row[a.name] = float(rng.uniform(a.low, a.high))
            else:
                row[a.name] = a.values[int(rng.integers(len(a.values)))]
        out.append(row)
    return out


def expand(spec: SweepSpec) -> list[Run]:
    """The sweep's runs, in order: each combination of the axes (``mode``) ``repeats`` times."""
    runs = []
    for values in _combinations(spec):
        for r in range(spec.repeats):
            vals = {**values, "repeat": r} if spec.repeats > 1 else values
            runs.append(Run(run_id(spec.target, spec.base.name, vals, r), vals, r))
    return runs


# --- reading ------------------------------------------------------------------------------------------------


def _resolve(name: str, folder: Path) -> Path:
    from mavlift.config.shipped import resolve_config

    p = Path(name).expanduser()
    if not p.is_absolute() and (folder / p).exists():
        return folder / p
    return Path(resolve_config(name))


def _flatten_axes(data: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``[axes]`` as (dotted name, value): ``params.m3 = [...]`` (a nested table in TOML) and ``"params.m3" =
    [...]`` are the same axis; a table of ``low``/``high`` alone is a range, not a nesting."""
    out = []
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and not (set(v) and set(v) <= {"low", "high"}):
            out += _flatten_axes(v, name + ".")
        else:
            out.append((name, v))
    return out


def _check_axis_name(t: Table, name: str, target: str) -> None:
    head, _, rest = name.partition(".")
    if name in ("law", "seed", "wind"):
        if target == "offline" and name != "law":
            raise t.err(name, f"has no effect on the offline target (a deterministic simulation without {name})")
        return
    if head == "faults":
        if target not in EMULATOR_TARGETS:
            raise t.err(name, f"link faults are the emulator's: not on target {target!r}")
        if rest not in BOTH_WAY_FAULTS | OTHER_FAULTS:
            from mavlift.config.files import did_you_mean

            hint = did_you_mean(rest, sorted(BOTH_WAY_FAULTS | OTHER_FAULTS))
            raise t.err(name, f"unknown fault {rest!r}" + (f" (did you mean faults.{hint}?)" if hint else ""))
        return
    if head == "emulator":
        if target not in EMULATOR_TARGETS:
            raise t.err(name, f"the emulator's settings: not on target {target!r}")
        if rest.count(".") < 1:
            raise t.err(name, "must be emulator.TABLE.KEY")
        return
    if head not in SCENARIO_TABLES or not rest:
        from mavlift.config.files import did_you_mean

        hint = did_you_mean(head, sorted(SCENARIO_TABLES | {"faults", "emulator", "law", "seed", "wind"}))
        near = f" (did you mean {hint}?)" if hint else ""
        raise t.err(name, f"unknown axis: not law, seed, wind, faults.KEY, emulator.TABLE.KEY or a TABLE.KEY of "
                          f"the base config{near}")  # fmt: skip


def _axis(t: Table, name: str, raw: Any, mode: str) -> Axis:
    if isinstance(raw, dict):
        if mode != "random":
            raise t.err(name, f'a range (low, high) needs mode = "random" (mode is {mode!r}); give a list')
        lo, hi = raw.get("low"), raw.get("high")
        for k, v in (("low", lo), ("high", hi)):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
                raise t.err(f"{name}.{k}", f"must be a finite number, got {v!r}")
        assert lo is not None and hi is not None
        try:
            return Axis(name, low=float(lo), high=float(hi))
        except FieldError as exc:
            raise t.err(name, exc.problem) from None
    if not isinstance(raw, list):
        raise t.err(name, f"must be a list of values (or, in random mode, a table low/high), got {raw!r}")
    try:
        return Axis(name, values=tuple(raw))
    except FieldError as exc:
        raise t.err(name, exc.problem) from None


def load_sweep_spec(path: str | Path, *, check_runs: bool = True) -> SweepSpec:
    """Read and check a sweep file. ``check_runs``: build every run's config and read it with the config reader
    (so a refused value is this file's error). Raises ``ConfigError``: one line, ``FILE: TABLE.KEY: problem``."""
    from mavlift.config.files import build

    src = str(path)
    data = read_toml(path)
    root = Table(data, "", src, {"sweep": REQUIRED, "axes": None})
    st = root.sub("sweep", SWEEP_KEYS)
    assert st is not None
    folder = Path(path).parent
    target = st.string("target", TARGETS)
    base = _resolve(st.text("base"), folder)
    if not base.exists():
        raise st.err("base", f"no such config file {st.data['base']!r} (relative to the sweep file, or a shipped "
                             "name: mavlift configs)")  # fmt: skip
    base_doc = read_toml(base)
    emulator = st.raw("emulator")
    emu_path: Path | None = None
    if emulator is not None:
        if target not in EMULATOR_TARGETS:
            raise st.err("emulator", f"the emulator's settings file: only for the emulator targets, not {target!r}")
        emu_path = _resolve(st.text("emulator"), folder)
        if not emu_path.exists():
            raise st.err("emulator", f"no such file {emulator!r}")
    elif target == "emulator-3d":
        from mavlift.config.shipped import shipped_config

        emu_path = shipped_config("emulator_3d")
    mode = st.string("mode", MODES)
    at = root.sub_or_empty("axes", None)
    axes = []
    for name, raw in _flatten_axes(at.data):
        at.used.add(name.split(".")[0])
        _check_axis_name(at, name, target)
        axes.append(_axis(at, name, raw, mode))
    if mode == "list" and len({len(a.values) for a in axes}) > 1:
        lens = ", ".join(f"{a.name}: {len(a.values)}" for a in axes)
        raise at.table_err(f'mode = "list" zips the axes: they must be of one length ({lens})')
    name = st.raw("name") or Path(path).stem
    spec = build(
        st, SweepSpec, source=src, name=str(name), base=base, target=target, axes=tuple(axes), mode=mode,
        samples=st.integer("samples"), seed=st.integer("seed"), repeats=st.integer("repeats"),
        timeout_s=st.number("timeout_s"), retries=st.integer("retries"), chunk=st.integer("chunk"),
        emulator=emu_path, fast_emulator=st.boolean("fast_emulator"), px4_build=str(st.raw("px4_build") or ""),
        base_doc=base_doc,
    )  # fmt: skip
    st.done()
    root.done()
    _check_target(spec, st)
    if check_runs:
        check_run_configs(spec)
    return spec


def _check_target(spec: SweepSpec, st: Table) -> None:
    from mavlift.config.files import plant_kind_of

    try:
        kind, _ = plant_kind_of(spec.base_doc.get("plant"), str(spec.base))
    except ValueError as exc:
        raise st.err("base", str(exc)) from None
    if spec.target in PLANT3D_TARGETS and kind != "3d":
        raise st.err("target", f"{spec.target!r} flies the 3-D plant: the base config's [plant] must have "
                               f"kind = \"3d\" ({spec.base.name} has {kind!r})")  # fmt: skip
    if spec.target in ("emulator", "px4-sih", "offline") and kind == "3d":
        want = "emulator-3d" if spec.target == "emulator" else "px4-3d"
        if spec.target == "offline":
            raise st.err("target", "the base config's [plant] is the 3-D plant; offline runs the 7-DOF model only "
                                   "(use target = \"emulator-3d\")")  # fmt: skip
        raise st.err("target", f"the base config's [plant] is the 3-D plant: use target = {want!r}")
    if spec.is_px4:
        from mavlift.backends.px4_sitl import require_px4_build

        try:
            require_px4_build(spec.px4_build or None)
        except ValueError as exc:
            raise st.err("px4_build", str(exc).splitlines()[0]) from None


def check_run_configs(spec: SweepSpec) -> None:
    """Build every distinct value of every axis into the base config and read it with the config reader; a value
    it refuses is the axis's error, naming the value's index. One axis at a time (the others at the base's
    values), then every run whole (an error only a combination makes names the run)."""
    from mavlift.sweep.toml import materialise

    seen: set[str] = set()
    for a in spec.axes:
        for i, v in enumerate(a.values or (a.low, a.high)):
            try:
                _read_back(spec, materialise(spec, {a.name: v}).scenario)
            except (ConfigError, FieldError, ValueError) as exc:
                raise ConfigError(f"value {_short(v)}: {_problem(exc)}", file=spec.source,
                                  field=f"axes.{a.name}[{i}]") from None  # fmt: skip
    for run in spec.runs():
        key = json.dumps(run.values, sort_keys=True, default=str)
        if key in seen:
            continue
        seen.add(key)
        try:
            _read_back(spec, materialise(spec, run.values).scenario)
        except (ConfigError, FieldError, ValueError) as exc:
            raise ConfigError(f"run {run.run_id} ({run.label()}): {_problem(exc)}", file=spec.source,
                              field="axes") from None  # fmt: skip


def _problem(exc: Exception) -> str:
    if isinstance(exc, ConfigError):
        return ": ".join(p for p in (exc.field, exc.problem) if p)
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _read_back(spec: SweepSpec, doc: Mapping[str, Any]) -> None:
    from mavlift.config.load import mission_from_dict, scenario_from_dict
    from mavlift.control.registry import UnknownLawError, check_law_name

    law = (doc.get("mission") or {}).get("law", "energy")
    try:
        check_law_name(str(law))
    except UnknownLawError as exc:
        raise ValueError(f"mission.law: {str(exc).splitlines()[0]}") from None

    data = json.loads(json.dumps(doc))  # the reader may keep references: a copy of its own
    src = spec.base.name
    scenario = scenario_from_dict(data, src, default_name=spec.base.stem)
    if not spec.is_offline:
        mission_from_dict(data, src, scenario, spec.base.parent)
