"""Scenarios: typed, frozen parameters loaded from TOML, validated on load.

A scenario file may start with ``extends = "other-scenario"``: the other file is loaded
first and this one's tables are merged over it key by key. Unknown keys, wrong types and
out-of-range values raise :class:`ScenarioError` with a one-line message naming the key.
The L1 design conditions (4.15)-(4.16) and the safety-margin inequalities of Section
4.3.2 are checked for every scenario (:func:`check_design`).

Besides the core tables of :class:`Scenario`, a plug-in may add its own table (the
positioning service's ``[positioning]``, a vehicle kind's parameters) with
:func:`register_section`: a frozen dataclass validated like the core ones, then by the
plug-in's own check; ``s.<name>`` reads it.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from fleet import plugins
from fleet.control import guidance, inner, l1
from fleet.control.kanayama import KanayamaParams
from fleet.control.l1 import L1Params
from fleet.scenario import faults
from fleet.scenario.schema import (  # noqa: F401 (the tables' types are the package's API)
    ArenaSpec,
    ChannelSpec,
    DesignSpec,
    DisturbanceSpec,
    EstimatorSpec,
    FaultSpec,
    FlockingSpec,
    InnerSpec,
    LinkSpec,
    PISpec,
    PlantSpec,
    ProportionalSpec,
    RadioSpec,
    RunSpec,
    TargetSpec,
)
from fleet.sim import cells


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message is one line, fit for a terminal."""


# ----------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class Scenario:
    run: RunSpec = RunSpec()
    arena: ArenaSpec = ArenaSpec()
    target: TargetSpec = TargetSpec()
    flocking: FlockingSpec = FlockingSpec()
    outer: KanayamaParams = KanayamaParams(1.0, 1.0, 1.0)
    inner: InnerSpec = InnerSpec()
    plant: PlantSpec = PlantSpec()
    radio: RadioSpec = RadioSpec()
    estimator: EstimatorSpec = EstimatorSpec()
    design: DesignSpec = DesignSpec()
    faults: tuple[FaultSpec, ...] = ()  # [[faults]]: scheduled faults (fleet.scenario.faults)
    # the registered sections' tables, by name (default: each section's own defaults)
    sections: tuple[tuple[str, Any], ...] = dataclasses.field(default_factory=lambda: _default_sections())

    def __getattr__(self, name: str) -> Any:  # s.positioning: a registered section
        if not name.startswith("__"):
            for key, value in self.__dict__.get("sections", ()):
                if key == name:
                    return value
        raise AttributeError(f"scenario has no section '{name}'")

    @property
    def name(self) -> str:
        return self.run.name

    @property
    def h(self) -> float:
        return self.run.tick_s / self.run.substeps

    @property
    def ticks(self) -> int:
        return int(round(self.run.duration_s / self.run.tick_s))

    def with_section(self, name: str, value: Any) -> "Scenario":
        """A copy with a registered section's table replaced, not validated again (as
        ``dataclasses.replace`` does for the core tables)."""
        if name not in dict(self.sections):
            raise KeyError(f"scenario has no section '{name}'")
        return dataclasses.replace(self, sections=tuple((n, value if n == name else v) for n, v in self.sections))

    def replace(self, **sections: dict[str, Any]) -> "Scenario":
        """A copy with some keys changed, validated like a file: ``replace(run={"robots": 5})``."""
        return from_dict(merge(to_dict(self), sections), self.name)


# ----------------------------------------------------------------------------- plug-in sections


@dataclass(frozen=True)
class Section:
    """A scenario table a plug-in adds: its frozen dataclass and its own check (which
    raises :class:`ScenarioError` with a one-line message)."""

    name: str
    spec: type
    validate: Callable[[Any], None] | None = None
    check: Callable[["Scenario"], None] | None = None  # relations with the other tables


_SECTIONS: dict[str, Section] = {}
_VEHICLES: set[str] = set()
DEFAULT_VEHICLE = "robot"  # the unicycle robots of Chapter 4, which the core tables describe
_CORE = tuple(f.name for f in dataclasses.fields(Scenario) if f.name != "sections")


def register_section(
    name: str,
    spec: type,
    validate: Callable[[Any], None] | None = None,
    check: Callable[["Scenario"], None] | None = None,
) -> None:
    """Add the table ``[name]``, read into the frozen dataclass ``spec``; ``validate(table)``
    checks the table alone, ``check(scenario)`` its relations with the rest of the scenario
    (both raise :class:`ScenarioError`)."""
    if name in _CORE or name in _SECTIONS or name in ("sections", "extends"):
        raise TypeError(f"scenario section '{name}' exists already")
    _SECTIONS[name] = Section(name, spec, validate, check)


def register_vehicle(name: str) -> None:
    """Let ``run.vehicle`` name a vehicle node kind (:func:`fleet.nodes.register` calls it)."""
    _VEHICLES.add(name)


def _default_sections() -> tuple[tuple[str, Any], ...]:
    plugins.load()
    return tuple((n, _SECTIONS[n].spec()) for n in sorted(_SECTIONS))


def section_names() -> list[str]:
    plugins.load()
    return sorted(_SECTIONS)


# ----------------------------------------------------------------------------- strict conversion


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"{where}: expected a table")
        return _build(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{where}: expected an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    raise TypeError(f"unsupported schema type {tp!r} at {where}")  # a bug in the schema, not input


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ScenarioError(f"{where}: unknown key '{key}' (known: {', '.join(sorted(names))})")
    kwargs = {k: _convert(hints[k], v, f"{where}.{k}" if where else k) for k, v in data.items()}
    return cls(**kwargs)


def to_dict(obj: Any) -> Any:
    """A plain dict (TOML/JSON-able) of a scenario or any part of it; the inverse of
    :func:`from_dict`."""
    if isinstance(obj, Scenario):
        out = {name: to_dict(getattr(obj, name)) for name in _CORE}
        out.update((name, to_dict(value)) for name, value in obj.sections)
        return out
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` merged into ``base`` key by key (tables recursively): a scenario override."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


# ----------------------------------------------------------------------------- validation


def _require(ok: bool, msg: str) -> None:
    if not ok:
        raise ScenarioError(msg)


def validate(s: Scenario) -> None:
    """Range checks on individual values and their obvious relations."""
    r, a, f, rad = s.run, s.arena, s.flocking, s.radio
    _require(1 <= r.robots <= 1000, f"run.robots must be in 1..1000, got {r.robots}")
    _require(r.duration_s > 0, f"run.duration_s must be > 0, got {r.duration_s}")
    _require(0 < r.tick_s <= 1.0, f"run.tick_s must be in (0, 1], got {r.tick_s}")
    _require(1 <= r.substeps <= 1000, f"run.substeps must be in 1..1000, got {r.substeps}")
    _require(1 <= r.guidance_every <= r.substeps, "run.guidance_every must be in 1..substeps")
    _require(r.transient_s >= 0, "run.transient_s must be >= 0")
    _require(r.hang_timeout_s > 0, f"run.hang_timeout_s must be > 0, got {r.hang_timeout_s}")
    _require(r.vehicle in _VEHICLES, f"run.vehicle must be one of {', '.join(sorted(_VEHICLES))}; got '{r.vehicle}'")
    _require(
        a.init_x_m[0] < a.init_x_m[1] and a.init_y_m[0] < a.init_y_m[1],
        "arena.init_x_m/init_y_m must be [low, high] with low < high",
    )
    _require(a.body_radius_m > 0 and s.target.body_radius_m > 0, "body_radius_m must be > 0")
    tg = s.target
    _require(tg.process_noise_psd_m2ps3 >= 0, "target.process_noise_psd_m2ps3 must be >= 0")
    _require(
        tg.process_noise_psd_m2ps3 == 0 or not (tg.waypoints_m or tg.heading_schedule),
        "target.process_noise_psd_m2ps3 applies to a straight path only (no waypoints_m, no heading_schedule)",
    )
    if tg.speed_wave_mps or tg.turn_wave_radps:
        _require(tg.wave_radps > 0, "target: a weaving path (speed_wave_mps, turn_wave_radps) needs wave_radps > 0")
        _require(
            not (tg.waypoints_m or tg.heading_schedule or tg.process_noise_psd_m2ps3),
            "target: a weaving path takes no waypoints_m, heading_schedule or process noise",
        )
        _require(
            tg.speed_mps > abs(tg.speed_wave_mps),
            f"target: a weaving path needs speed_mps > |speed_wave_mps| (it never stops), got {tg.speed_mps:g}, {tg.speed_wave_mps:g}",
        )
    _require(tg.wave_radps >= 0, "target.wave_radps must be >= 0")
    _require(0 < f.r_c_m < f.r_d_m < f.r_i_m, f"need 0 < flocking.r_c_m < r_d_m < r_i_m, got {f.r_c_m}, {f.r_d_m}, {f.r_i_m}")
    _require(0 < f.R_c_m < f.R_d_m, f"need 0 < flocking.R_c_m < R_d_m, got {f.R_c_m}, {f.R_d_m}")
    for k in ("k_v", "k_omega", "k_1", "k_2", "h", "turn_rate_max_rps"):
        _require(getattr(f, k) > 0, f"flocking.{k} must be > 0, got {getattr(f, k)}")
    _require(f.stop_margin_m >= 0, "flocking.stop_margin_m must be >= 0")
    _require(
        0 < f.speed_min_mps < f.speed_max_mps,
        "need 0 < flocking.speed_min_mps < speed_max_mps (the Kanayama lemmas need v_s > 0)",
    )
    _require(
        f.speed_max_mps <= s.plant.v.limit,
        f"flocking.speed_max_mps ({f.speed_max_mps}) exceeds the robot's speed limit plant.v.limit ({s.plant.v.limit})",
    )
    _require(
        f.turn_rate_max_rps <= s.plant.w.limit,
        f"flocking.turn_rate_max_rps ({f.turn_rate_max_rps}) exceeds the robot's turn-rate limit plant.w.limit ({s.plant.w.limit})",
    )
    for k in ("k_x", "k_y", "k_theta"):
        _require(getattr(s.outer, k) > 0, f"outer.{k} must be > 0")
    _require(s.inner.kind in inner.names(), f"inner.kind must be one of {', '.join(inner.names())}; got '{s.inner.kind}'")
    _require(
        s.flocking.law in guidance.names(), f"flocking.law must be one of {', '.join(guidance.names())}; got '{s.flocking.law}'"
    )
    for key in ("period_s", "sense_period_s"):
        T = getattr(s.inner, key)
        if T != 0.0:
            steps = T / s.h
            _require(
                T > 0 and round(steps) >= 1 and abs(steps - round(steps)) < 1e-9,
                f"inner.{key} must be 0 or a whole number of onboard steps h = {s.h:g} s, got {T:g}",
            )
    for ch in ("v", "w"):
        c: ChannelSpec = getattr(s.plant, ch)
        _require(c.a >= 0 and c.b > 0 and c.limit > 0, f"plant.{ch}: need a >= 0, b > 0, limit > 0")
        _require(0 <= c.a_spread < 1 and 0 <= c.b_spread < 1, f"plant.{ch}: spreads must be in [0, 1)")
        _require(c.lag_s >= 0 and c.gain_factor > 0, f"plant.{ch}: need lag_s >= 0 and gain_factor > 0")
        for k in ("m", "c", "gamma", "sigma_bound"):
            _require(getattr(getattr(s.inner, f"l1_{ch}"), k) > 0, f"inner.l1_{ch}.{k} must be > 0")
    _require(rad.range_m > 0, "radio.range_m must be > 0")
    _require(rad.period_s >= r.tick_s, "radio.period_s must be at least run.tick_s")
    _require(0 <= rad.loss < 1, f"radio.loss must be in [0, 1), got {rad.loss}")
    _require(rad.burst_len >= 1, f"radio.burst_len must be >= 1, got {rad.burst_len}")
    # Gilbert-Elliott: P(good->bad) = loss / (L (1 - loss)) is a probability iff loss <= L / (1 + L)
    _require(
        rad.burst_len == 1 or rad.loss <= rad.burst_len / (1 + rad.burst_len),
        f"radio: with burst losses need loss <= burst_len / (1 + burst_len), got loss {rad.loss:g}, burst_len {rad.burst_len:g}",
    )
    _require(rad.latency_ms >= 0 and rad.jitter_ms >= 0, "radio latency and jitter must be >= 0")
    _require(rad.cell_m >= 0, f"radio.cell_m must be >= 0 (0: no cells), got {rad.cell_m}")
    _require(rad.cell_margin_m > 0, f"radio.cell_margin_m must be > 0, got {rad.cell_margin_m}")
    if rad.cell_m > 0:  # cells that small are every cell for every robot (fleet.sim.cells.area)
        widths = 2 * (rad.range_m + rad.cell_margin_m) / rad.cell_m  # up to ceil(widths) + 1 cells a side
        least = 2 * (rad.range_m + rad.cell_margin_m) / (cells.MAX_AREA_SIDE - 1)
        _require(
            widths <= cells.MAX_AREA_SIDE - 1,
            f"radio.cell_m = {rad.cell_m:g}: a listening area (range_m + cell_margin_m = "
            f"{rad.range_m + rad.cell_margin_m:g} m each way) would be {math.ceil(min(widths, 1e300)) + 1:.3g} cells a side, more than "
            f"{cells.MAX_AREA_SIDE}; use cells of at least {least:.3g} m, or 0 for none",
        )
    for ln in rad.links:
        _require(0 <= ln.loss <= 1 and ln.latency_ms >= 0, "radio.links: need 0 <= loss <= 1 and latency_ms >= 0")
    for name, value in s.sections:
        check = _SECTIONS[name].validate
        if check is not None:
            check(value)
        if _SECTIONS[name].check is not None:
            _SECTIONS[name].check(s)
    try:
        faults.schedule(s)
    except faults.FaultError as exc:
        raise ScenarioError(str(exc)) from None
    e = s.estimator
    _require(0 < e.pos_gain <= 1 and 0 < e.heading_gain <= 1, "estimator gains must be in (0, 1]")
    _require(s.design.d_e_m > 0, "design.d_e_m must be > 0")


def channel_corners(c: ChannelSpec) -> list[tuple[float, float]]:
    """The (a, b) corners of a channel's heterogeneity box."""
    return [(c.a * (1 + sa), c.b * (1 + sb)) for sa in (-c.a_spread, c.a_spread) for sb in (-c.b_spread, c.b_spread)]


def check_design(s: Scenario) -> dict[str, float]:
    """Check the L1 conditions and the Section 4.3.2 margins; return the computed numbers.

    - (4.15): H(s) stable and (4.16): ||H (1 - C)||_L1 L < 1 for each channel at every
      corner of the plant's heterogeneity box (only when the inner loop is L1).
    - r_d <= r' <= r - 2 d_e: simulators that interact are carried by robots that hear each other.
    - r_c - 2 d_e >= 2 body radius: simulators never closer than r_c keep robots apart.
    - R_c - d_e >= robot + target body radius: likewise against the (real) target.

    Only for the unicycle robots (``run.vehicle = "robot"``); another vehicle kind checks
    its own design with its section's ``check``.
    """
    out: dict[str, float] = {}
    if s.run.vehicle != DEFAULT_VEHICLE:  # the tables checked here describe the unicycle robots
        return out
    if inner.kind(s.inner.kind).l1_design:
        for ch, lip in (("v", s.design.lipschitz_v), ("w", s.design.lipschitz_w)):
            p: L1Params = getattr(s.inner, f"l1_{ch}")
            worst = 0.0
            for a, b in channel_corners(getattr(s.plant, ch)):
                _require(l1.h_stable(a, b, p), f"inner.l1_{ch}: H(s) of (4.15) is unstable for plant a={a:g}, b={b:g}")
                worst = max(worst, l1.l1_condition(a, b, p))
            out[f"l1_norm_{ch}"] = worst
            _require(worst * lip < 1.0, f"inner.l1_{ch}: ||H(1-C)||_L1 * L = {worst:.3g} * {lip:g} >= 1 violates (4.16)")
    f, d_e = s.flocking, s.design.d_e_m
    _require(
        f.r_d_m <= f.r_i_m <= s.radio.range_m - 2 * d_e,
        f"need r_d <= r' <= r - 2 d_e: {f.r_d_m:g} <= {f.r_i_m:g} <= {s.radio.range_m:g} - 2*{d_e:g} fails (Section 4.3.2)",
    )
    contact = 2 * s.arena.body_radius_m
    _require(f.r_c_m - 2 * d_e >= contact, f"need r_c - 2 d_e >= 2 body radius: {f.r_c_m:g} - 2*{d_e:g} < {contact:g}")
    _require(
        f.R_c_m - d_e >= s.arena.body_radius_m + s.target.body_radius_m,
        f"need R_c - d_e >= robot + target radius: {f.R_c_m:g} - {d_e:g} < {s.arena.body_radius_m + s.target.body_radius_m:g}",
    )
    out["interaction_margin_m"] = s.radio.range_m - 2 * d_e - f.r_i_m
    out["contact_margin_m"] = f.r_c_m - 2 * d_e - contact
    return out


def from_dict(data: dict[str, Any], name: str = "") -> Scenario:
    plugins.load()
    data = dict(data)
    data.pop("extends", None)
    extra = {n: data.pop(n, {}) for n in sorted(_SECTIONS)}
    unknown = sorted(set(data) - set(_CORE))
    if unknown:
        raise ScenarioError(f"unknown key '{unknown[0]}' (known: {', '.join(sorted((*_CORE, *_SECTIONS)))})")
    s = _build(Scenario, data, "")
    parts = []
    for n, value in extra.items():
        if not isinstance(value, dict):
            raise ScenarioError(f"{n}: expected a table")
        parts.append((n, _build(_SECTIONS[n].spec, value, n)))
    s = dataclasses.replace(s, sections=tuple(parts))
    if name and not s.run.name:
        s = dataclasses.replace(s, run=dataclasses.replace(s.run, name=name))
    validate(s)
    check_design(s)
    return s


# ----------------------------------------------------------------------------- files


def _scenario_dir() -> Path:
    return Path(str(resources.files("fleet.scenario") / "builtin"))


_DIRS: list[Path] = []  # scenario directories of plug-ins (register_scenario_dir)


def register_scenario_dir(path: str | Path) -> None:
    """Let scenarios in ``path`` (``NAME.toml``) be loaded by name, after the built-in ones."""
    if Path(path) not in _DIRS:
        _DIRS.append(Path(path))


def builtin_names() -> list[str]:
    """The project's own scenarios."""
    return sorted(p.stem for p in _scenario_dir().glob("*.toml"))


def names() -> list[str]:
    """Every scenario that loads by name: the built-in ones, then the plug-ins'."""
    plugins.load()
    seen = builtin_names()
    for d in _DIRS:
        seen += sorted(p.stem for p in d.glob("*.toml") if p.stem not in seen)
    return seen


def _find(ref: str) -> Path | None:
    for d in (_scenario_dir(), *_DIRS):
        path = d / f"{ref}.toml"
        if path.exists():
            return path
    return None


def _read(ref: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    path = Path(ref)
    if not (path.suffix == ".toml" and path.exists()):
        plugins.load()
        found = _find(ref)
        if found is None:
            raise ScenarioError(f"unknown scenario '{ref}' (known: {', '.join(names())}; or give a .toml path)")
        path = found
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path.name}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path.name}: not valid TOML: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    base = data.get("extends")
    if base is not None:
        if not isinstance(base, str) or base in seen:
            raise ScenarioError(f"{path.name}: bad or circular 'extends' {base!r}")
        named = "name" in (data.get("run") or {})
        data = merge(_read(base, (*seen, ref)), data)
        data.pop("extends", None)
        data.setdefault("run", {})
        if not named:  # a derived scenario is called after its own file, not its base's
            data["run"]["name"] = path.stem
    return data


@cache
def load(ref: str) -> Scenario:
    """Load a built-in scenario by name, or a ``.toml`` file by path."""
    data = _read(ref)
    try:
        return from_dict(data, Path(ref).stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{Path(ref).stem}: {exc}") from None


def describe(s: Scenario) -> str:
    return s.run.description.strip().splitlines()[0] if s.run.description.strip() else ""
