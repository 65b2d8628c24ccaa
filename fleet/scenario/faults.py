"""Faults on a schedule (pure): the ``[[faults]]`` tables of a scenario and the ``--fault``
specs of the command line, resolved to the ticks they act at.

A spec is ``KIND[:WHAT]@WHEN``; ``WHEN`` is ``T`` (an instant, or from ``T`` to the end of
the run) or ``T0-T1`` (the window ``[T0, T1)``), each ``T`` in seconds (``10``, ``10s``,
``12.5s``, ``500ms``), rounded to the nearest tick (``round(T / tick_s)``, the same in every
process):

======================================  ===============================================
``kill:robot-3@10s``                    robot 3 stops at 10 s: it publishes nothing more
                                        (its rows stay NaN, as a crashed robot's do)
``restart:robot-3@15s``                 robot 3 starts afresh at 15 s: estimate and
                                        simulator from its true pose at that moment
                                        (after a kill, or a reboot of a running robot)
``freeze:robot-5@12s-14s``              robot 5 hangs: no tick runs, nothing is heard
                                        or published, then it carries on where it was
``partition:0-9|10-29@30s-40s``         no radio between the groups (a robot in no
                                        group hears and is heard by all)
``link:3-7@10s-20s``                    the radio link between robots 3 and 7 is down
``camera-off:2@20s-25s``                camera 2 takes no frames (``camera-off@...``: all)
``positioning-off@20s-25s``             the positioning service stops (no frames, no
                                        broadcasts)
======================================  ===============================================

The same as a scenario table::

    [[faults]]
    kind = "partition"
    groups = ["0-9", "10-29"]
    start_s = 30.0
    end_s = 40.0

A radio fault acts on the messages *sent* during its window (the message's tick), so both
transports drop the same messages. Bad schedules (an unknown kind or robot, an end before
the start, windows of one fault on one target that overlap, a kill of a dead robot, a
freeze of a dead one) raise :class:`FaultError`, a one-line
:class:`fleet.scenario.ScenarioError`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from fleet.scenario.schema import FaultSpec
from fleet.wire.messages import FaultCommand

ROBOT_FAULTS = ("kill", "restart", "freeze")
KINDS = (*ROBOT_FAULTS, "partition", "link", "camera-off", "positioning-off")
INSTANT = ("kill", "restart")  # the others act over a window


class FaultError(ValueError):
    """A fault spec or schedule that cannot be run (one line). The scenario package maps it
    to :class:`fleet.scenario.ScenarioError`."""


@dataclass(frozen=True)
class Fault:
    """One fault resolved to ticks: it acts over ticks ``start <= k < end`` (an instant
    fault: at tick ``start``; ``end`` is then ``start + 1``)."""

    kind: str
    start: int
    end: int
    robot: int = -1
    camera: int = -1
    link: tuple[int, ...] = ()
    groups: tuple[frozenset[int], ...] = ()

    def active(self, k: int) -> bool:
        return self.start <= k < self.end


# ----------------------------------------------------------------------------- specs


def _ids(text: str, spec: str) -> list[int]:
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            a, b = int(lo), int(hi or lo)
            if b < a:
                raise ValueError
            out.extend(range(a, b + 1))
    except ValueError:
        raise FaultError(f"fault '{spec}': bad robot id list '{text}' (use e.g. 0-9,12)") from None
    return out


_TIME = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*(s|ms)?\s*$")


def _seconds(text: str, spec: str) -> float:
    mt = _TIME.match(text)
    if mt is None:
        raise FaultError(f"fault '{spec}': bad time '{text}' (use e.g. 10s, 12.5, 500ms)")
    v = float(mt.group(1))
    return v * 1e-3 if mt.group(2) == "ms" else v


def _robot(text: str, spec: str) -> int:
    mt = re.fullmatch(r"\s*(?:robot[-/]?)?([0-9]+)\s*", text)
    if mt is None:
        raise FaultError(f"fault '{spec}': bad robot '{text}' (use e.g. robot-3)")
    return int(mt.group(1))


def parse(spec: str) -> FaultSpec:
    """A ``--fault`` spec (module docstring) as the scenario's :class:`FaultSpec`."""
    head, at, when = spec.partition("@")
    if not at or not when.strip():
        raise FaultError(f"fault '{spec}': expected KIND[:WHAT]@TIME or @START-END (e.g. kill:robot-3@10s)")
    kind, _, what = head.strip().partition(":")
    kind = kind.strip()
    if kind not in KINDS:
        raise FaultError(f"fault '{spec}': unknown kind '{kind}' (known: {', '.join(KINDS)})")
    t0, dash, t1 = when.partition("-")
    start = _seconds(t0, spec)
    end = _seconds(t1, spec) if dash else -1.0
    kw: dict[str, Any] = {}
    if kind in ROBOT_FAULTS:
        kw["robot"] = _robot(what, spec)
    elif kind == "partition":
        kw["groups"] = tuple(g.strip() for g in what.split("|"))
        for g in kw["groups"]:
            _ids(g, spec)
    elif kind == "link":
        ids = re.fullmatch(r"\s*(?:robot-)?([0-9]+)\s*-\s*(?:robot-)?([0-9]+)\s*", what)
        if ids is None:
            raise FaultError(f"fault '{spec}': a link is two robot ids, e.g. link:3-7@10s-20s")
        kw["link"] = (int(ids.group(1)), int(ids.group(2)))
    elif kind == "camera-off":
        kw["camera"] = -1 if what.strip() in ("", "all") else _robot(what, spec)
    elif what.strip():
        raise FaultError(f"fault '{spec}': {kind} takes no target")
    return FaultSpec(kind=kind, start_s=start, end_s=end, **kw)


def _t(x: float) -> str:
    return f"{x:g}s"


def describe(f: FaultSpec) -> str:
    """The spec string of a fault (the inverse of :func:`parse`)."""
    when = _t(f.start_s) + (f"-{_t(f.end_s)}" if f.end_s >= 0 else "")
    what = {
        "partition": "|".join(f.groups),
        "link": "-".join(map(str, f.link)),
        "camera-off": "" if f.camera < 0 else str(f.camera),
    }.get(f.kind, f"robot-{f.robot}" if f.kind in ROBOT_FAULTS else "")
    return f"{f.kind}{':' + what if what else ''}@{when}"


# ----------------------------------------------------------------------------- schedule


@dataclass(frozen=True)
class Schedule:
    """Every fault of a run in ticks, and what it means for each node at tick ``k``."""

    faults: tuple[Fault, ...] = ()
    specs: tuple[str, ...] = ()  # the spec string of each fault

    def robot_down(self, robot: int, k: int) -> str | None:
        """``"killed"`` or ``"frozen"`` while robot ``robot`` runs no tick at ``k``, else None."""
        for f in self.faults:
            if f.robot == robot and f.kind in ("kill", "freeze") and f.active(k):
                return "killed" if f.kind == "kill" else "frozen"
        return None

    def restarts(self, robot: int, k: int) -> bool:
        """True if robot ``robot`` starts afresh at tick ``k``."""
        return any(f.kind == "restart" and f.robot == robot and f.start == k for f in self.faults)

    def blocked(self, src: int, dst: int, k: int) -> bool:
        """True if a radio fault stops a message sent from ``src`` to ``dst`` in tick ``k``."""
        for f in self.faults:
            if not f.active(k):
                continue
            if f.kind == "link" and {src, dst} == set(f.link):
                return True
            if f.kind == "partition":
                gs = [i for i, g in enumerate(f.groups) if src in g]
                gd = [i for i, g in enumerate(f.groups) if dst in g]
                if gs and gd and gs != gd:
                    return True
        return False

    def plus(self, f: Fault, spec: str) -> "Schedule":
        """This schedule with a live fault added (a restart ends the robot's kill)."""
        kept = tuple(
            Fault(g.kind, g.start, f.start, g.robot)
            if f.kind == "restart" and g.kind == "kill" and g.robot == f.robot and g.active(f.start)
            else g
            for g in self.faults
        )
        return Schedule((*kept, f), (*self.specs, spec))

    def windows(self, kind: str) -> list[Fault]:
        return [f for f in self.faults if f.kind == kind]

    def changes(self, k: int) -> list[tuple[str, str]]:
        """The faults that begin (``"start"``) or end (``"end"``) at tick ``k``, with their specs."""
        out = []
        for f, spec in zip(self.faults, self.specs):
            if f.start == k:
                out.append(("start", spec))
            elif f.end == k and f.kind not in INSTANT:
                out.append(("end", spec))
        return out

    def active_specs(self, k: int) -> list[str]:
        """The specs of the windowed faults in force at tick ``k`` (and of dead robots)."""
        return [spec for f, spec in zip(self.faults, self.specs) if f.active(k) and f.kind != "restart"]


def _tick(t_s: float, tick_s: float) -> int:
    return int(round(t_s / tick_s))


def resolve(specs: tuple[FaultSpec, ...], tick_s: float, robots: int, ticks: int) -> Schedule:
    """Check a scenario's faults and resolve them to ticks; :class:`FaultError` if bad."""
    out: list[Fault] = []
    names: list[str] = []
    for fs in specs:
        spec = describe(fs)
        err = lambda msg, spec=spec: FaultError(f"fault '{spec}': {msg}")  # noqa: E731
        if fs.kind not in KINDS:
            raise FaultError(f"faults: unknown kind '{fs.kind}' (known: {', '.join(KINDS)})")
        if not (math.isfinite(fs.start_s) and fs.start_s >= 0):
            raise err("the start must be >= 0")
        start = _tick(fs.start_s, tick_s)
        if start >= ticks:
            raise err(f"starts at or after the run's end ({ticks * tick_s:g} s)")
        if fs.kind in INSTANT:
            if fs.end_s >= 0:
                raise err(f"{fs.kind} is an instant: give one time, not a window")
            end = start + 1
        elif fs.end_s < 0:
            end = ticks
        else:
            if fs.end_s <= fs.start_s:
                raise err("the end is not after the start")
            end = min(_tick(fs.end_s, tick_s), ticks)
            if end <= start:
                raise err(f"the window is shorter than one tick ({tick_s:g} s)")
        known = f"the run has {robots} robots: 0-{robots - 1}"
        groups: tuple[frozenset[int], ...] = ()
        link: tuple[int, ...] = ()
        if fs.kind in ROBOT_FAULTS:
            if not 0 <= fs.robot < robots:
                raise err(f"no robot {fs.robot} ({known})")
        elif fs.kind == "partition":
            groups = tuple(frozenset(_ids(g, spec)) for g in fs.groups)
            if len([g for g in groups if g]) < 2:
                raise err("a partition needs at least two groups, e.g. 0-9|10-29")
            for g in groups:
                bad = sorted(i for i in g if not 0 <= i < robots)
                if bad:
                    raise err(f"no robot {bad[0]} ({known})")
            for i, a in enumerate(groups):
                for b in groups[i + 1 :]:
                    if a & b:
                        raise err(f"robot {min(a & b)} is in two groups")
        elif fs.kind == "link":
            if len(fs.link) != 2 or fs.link[0] == fs.link[1]:
                raise err("a link is two different robot ids")
            for i in fs.link:
                if not 0 <= i < robots:
                    raise err(f"no robot {i} ({known})")
            link = tuple(fs.link)
        elif fs.kind == "camera-off":
            if fs.camera < -1:
                raise err("camera must be >= 0 (or -1: every camera)")
        out.append(Fault(fs.kind, start, end, fs.robot, fs.camera, link, groups))
        names.append(spec)
    _check_overlaps(out, names)
    order = sorted(range(len(out)), key=lambda i: (out[i].start, names[i]))
    return Schedule(tuple(out[i] for i in order), tuple(names[i] for i in order))


def _same_target(a: Fault, b: Fault) -> bool:
    if a.kind != b.kind:
        return False
    if a.kind == "link":
        return set(a.link) == set(b.link)
    if a.kind == "camera-off":
        return a.camera == b.camera or -1 in (a.camera, b.camera)
    return a.kind in ("partition", "positioning-off")


def _check_overlaps(out: list[Fault], names: list[str]) -> None:
    for i, a in enumerate(out):
        for j in range(i + 1, len(out)):
            b = out[j]
            if _same_target(a, b) and a.start < b.end and b.start < a.end:
                raise FaultError(f"faults '{names[i]}' and '{names[j]}' overlap (windows of one fault on one target)")
    # each robot's life: kills end at the next restart; a restart needs no kill (a reboot)
    robots = sorted({f.robot for f in out if f.kind in ROBOT_FAULTS})
    for r in robots:
        mine = sorted(((f.start, f.kind, n) for f, n in zip(out, names) if f.robot == r and f.kind in ROBOT_FAULTS))
        dead_since: int | None = None
        frozen_until = -1
        for start, kind, name in mine:
            if start < frozen_until:
                raise FaultError(f"fault '{name}': robot {r} is frozen then")
            if kind == "kill":
                if dead_since is not None:
                    raise FaultError(f"fault '{name}': robot {r} is dead already")
                dead_since = start
            elif kind == "restart":
                if dead_since == start:
                    raise FaultError(f"fault '{name}': robot {r} is killed at that tick")
                dead_since = None
            else:
                if dead_since is not None:
                    raise FaultError(f"fault '{name}': robot {r} is dead then")
                frozen_until = next(f.end for f, n in zip(out, names) if n == name)
    # a kill acts until the robot's next restart (or the end)
    for i, f in enumerate(out):
        if f.kind == "kill":
            nxt = [g.start for g in out if g.kind == "restart" and g.robot == f.robot and g.start > f.start]
            out[i] = Fault(f.kind, f.start, min(nxt) if nxt else _END, f.robot)


def parse_live(text: str) -> FaultSpec:
    """A live fault ``KIND[:WHAT]`` (``fleet fault``): a spec without its time."""
    return parse(text if "@" in text else text + "@0")


def command(fs: FaultSpec, duration_s: float = -1.0) -> FaultCommand:
    """The live message of a fault (its time is when it arrives)."""
    groups = tuple((i, g) for g, ids in enumerate(fs.groups) for i in _ids(ids, describe(fs)))
    a, b = fs.link if len(fs.link) == 2 else (-1, -1)
    return FaultCommand(KINDS.index(fs.kind), fs.robot, fs.camera, a, b, duration_s, groups)


def _spec(cmd: FaultCommand, k: int, tick_s: float) -> FaultSpec:
    kind = KINDS[cmd.kind]
    n: dict[int, set[int]] = {}
    for i, g in cmd.groups:
        n.setdefault(g, set()).add(i)
    groups = tuple(",".join(map(str, sorted(n[g]))) for g in sorted(n))
    link = (cmd.link_a, cmd.link_b) if kind == "link" else ()
    end = k * tick_s + cmd.duration_s if cmd.duration_s > 0 and kind not in INSTANT else -1.0
    return FaultSpec(kind, k * tick_s, end, cmd.robot, cmd.camera, link, groups)


def command_problem(cmd: FaultCommand, s: Any) -> str | None:
    """What makes a live fault command name no fault of a run of ``s`` (a robot it does not
    have, one group of a partition, ...), as one line; None if nothing does."""
    if not 0 <= cmd.kind < len(KINDS):
        return f"no fault kind {cmd.kind}"
    try:
        resolve((_spec(cmd, 0, s.run.tick_s),), s.run.tick_s, s.run.robots, s.ticks + 1)
    except FaultError as exc:
        return str(exc)
    return None


def from_command(cmd: FaultCommand, k: int, s: Any) -> tuple[Fault, str] | None:
    """The fault a live command starts at tick ``k`` of a run of ``s``, and its spec; None if
    it names no fault of the run (a command from the wire is checked, never trusted)."""
    if not 0 <= cmd.kind < len(KINDS):
        return None
    kind, tick_s = KINDS[cmd.kind], s.run.tick_s
    fs = _spec(cmd, k, tick_s)
    try:
        sched = resolve((fs,), tick_s, s.run.robots, s.ticks + 1)
    except FaultError:
        return None
    f = sched.faults[0]
    end = fs.end_s
    f = Fault(f.kind, k, k + 1 if kind in INSTANT else (_END if end < 0 else max(_tick(end, tick_s), k + 1)), *_tail(f))
    if kind == "kill":
        f = Fault("kill", k, _END, f.robot)
    return f, f"{sched.specs[0]} (live)"


def _tail(f: Fault) -> tuple[int, int, tuple[int, ...], tuple[frozenset[int], ...]]:
    return f.robot, f.camera, f.link, f.groups


_END = 1 << 62  # a kill with no restart lasts past any run's end


@lru_cache(maxsize=64)
def _cached(specs: tuple[FaultSpec, ...], tick_s: float, robots: int, ticks: int) -> Schedule:
    return resolve(specs, tick_s, robots, ticks)


def schedule(s: Any) -> Schedule:
    """The resolved fault schedule of a scenario (:class:`fleet.scenario.Scenario`)."""
    return _cached(s.faults, s.run.tick_s, s.run.robots, s.ticks)
