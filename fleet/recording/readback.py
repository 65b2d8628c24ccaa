"""Read a run's ``.rrd`` recording back into a :class:`fleet.analysis.record.Record`.

The recorder (:mod:`fleet.recording.sink`) logs, besides the views, a *record layer* that makes
the recording a complete record of the run:

* ``scenario``: the resolved scenario as a JSON text document (static);
* ``run``: seed, recording id and what the runtime said about itself (static JSON);
* ``record/initial``: every robot's starting pose, float64 (static);
* ``record/messages``: every message published in a tick, one component per message type
  (``Truth``, ``Telemetry``, ...) holding a flat float64 array, all logged in one call per
  tick; the static component ``<Type>.fields`` names the columns (``name:kind``, kind ``i``
  int, ``f`` float, ``b`` bool) and ``<Type>.tail`` the records of a variable-length last
  field, stored as a count followed by the flattened records;
* ``record/end``: written by ``close()``; its absence marks an interrupted run.

Integers up to 2**53 and every float64 survive exactly, so the rebuilt Record equals the
run's bit for bit (its ``trajectory_sha256`` is the run's). A recording cut short by a
signal or a crash is read up to its last flushed tick; a file whose tail was cut in the
middle of a message is first repaired with ``rerun rrd optimize`` (which keeps every
complete message).
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
import tempfile
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fleet import plugins
from fleet import scenario as sc
from fleet.analysis import summary as report
from fleet.analysis.record import Record
from fleet.recording import tools
from fleet.scenario import faults
from fleet.wire import messages as m
from fleet.wire import runtime as _runtime  # noqa: F401  (registers the runtime's message types)

RECORD = "record/messages"
_KIND = {int: "i", float: "f", bool: "b"}
_CAST = {"i": int, "f": float, "b": bool}


class ReadbackError(ValueError):
    """A file that is not a readable fleet recording (one-line message)."""


# ----------------------------------------------------------------------------- record layer codec


@dataclass(frozen=True)
class Layout:
    """How one message type is flattened into float64 values."""

    name: str
    fields: tuple[str, ...]
    kinds: str
    tail: str = ""  # name of the variable-length last field, if any
    tail_kinds: str = ""

    @classmethod
    def of(cls, msg_type: type) -> "Layout":
        hints = typing.get_type_hints(msg_type)
        names, kinds, tail, tail_kinds = [], [], "", ""
        for f in dataclasses.fields(msg_type):
            tp = hints[f.name]
            if tp in _KIND:
                names.append(f.name)
                kinds.append(_KIND[tp])
            else:  # tuple[tuple[...], ...]: the variable-length last field
                (rec,) = [a for a in typing.get_args(tp) if a is not Ellipsis]
                tail, tail_kinds = f.name, "".join(_KIND[t] for t in typing.get_args(rec))
        return cls(msg_type.__name__, tuple(names), "".join(kinds), tail, tail_kinds)

    def static(self) -> dict[str, Any]:
        """The static components that describe this layout in the recording."""
        out: dict[str, Any] = {f"{self.name}.fields": [f"{n}:{k}" for n, k in zip(self.fields, self.kinds)]}
        if self.tail:
            out[f"{self.name}.tail"] = [f"{self.tail}:{self.tail_kinds}"]
        return out

    def names(self) -> set[str]:
        """Every field name of the message type."""
        return set(self.fields) | ({self.tail} if self.tail else set())

    @classmethod
    def from_static(cls, name: str, fields: list[str], tail: list[str]) -> "Layout":
        names, kinds = zip(*(f.split(":") for f in fields)) if fields else ((), ())
        t, tk = tail[0].split(":") if tail else ("", "")
        return cls(name, tuple(names), "".join(kinds), t, tk)


def pack(layout: Layout, msgs: list[Any]) -> np.ndarray:
    """Flatten messages of one type into float64 values (see the module docstring)."""
    get = operator.attrgetter(*layout.fields)
    if not layout.tail:
        rows = [get(x) for x in msgs]
        return np.asarray(rows, dtype=np.float64).reshape(-1)
    out: list[float] = []
    tail = operator.attrgetter(layout.tail)
    for x in msgs:
        head = get(x)
        out.extend(head if isinstance(head, tuple) else (head,))
        recs = tail(x)
        out.append(len(recs))
        for r in recs:
            out.extend(r)
    return np.asarray(out, dtype=np.float64)


def unpack(layout: Layout, values: np.ndarray, msg_type: type) -> list[Any]:
    """Rebuild the messages :func:`pack` flattened (keyword construction, exact values)."""
    n = len(layout.fields)
    casts = [_CAST[k] for k in layout.kinds]
    vals = values.tolist()
    out = []
    if not layout.tail:
        for i in range(0, len(vals), n):
            out.append(msg_type(**{f: c(v) for f, c, v in zip(layout.fields, casts, vals[i : i + n])}))
        return out
    tcasts = [_CAST[k] for k in layout.tail_kinds]
    w = len(tcasts)
    i = 0
    while i < len(vals):
        kw = {f: c(v) for f, c, v in zip(layout.fields, casts, vals[i : i + n])}
        i += n
        count = int(vals[i])
        i += 1
        recs = []
        for _ in range(count):
            recs.append(tuple(c(v) for c, v in zip(tcasts, vals[i : i + w])))
            i += w
        kw[layout.tail] = tuple(recs)
        out.append(msg_type(**kw))
    return out


def message_types() -> dict[str, type]:
    """Every registered message class by name (every plug-in's and the runtime's)."""
    plugins.load()
    return {cls.__name__: cls for cls in m.registered_types()}


# ----------------------------------------------------------------------------- reading


@dataclass
class Recording:
    """A run read back from its recording."""

    record: Record
    seed: int
    info: dict[str, Any]
    last_tick: int  # every tick up to this one has every robot's truth recorded
    closed: bool  # the recorder closed the file (``record/end`` present)
    complete: bool  # closed, and every tick of the scenario recorded
    repaired: bool  # the file's tail was cut and had to be repaired first
    end: dict[str, float] = field(default_factory=dict)
    links: dict[int, np.ndarray] = field(default_factory=dict)  # tick -> (M, 2) delivered (src, dst)
    skipped_types: tuple[str, ...] = ()  # recorded message types this code does not know

    def trimmed(self) -> Record:
        """The record cut to the recorded ticks (the scenario's duration shortened to match)."""
        rec = self.record
        if self.last_tick >= rec.s.ticks:
            return rec
        if self.last_tick < 1:
            raise ReadbackError("the recording holds no complete tick")
        return rec.truncated(self.last_tick)


def repair(path: Path, out: Path) -> None:
    """Rewrite a recording whose tail was cut, keeping every complete message."""
    ok, why = tools.optimize(path, out)
    if not ok:
        raise ReadbackError(f"{path}: cannot repair the recording ({why})")


def _chunks(path: Path) -> list[Any]:
    from rerun.chunk import RrdReader  # rerun is heavy: loaded only when a recording is read

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer/manifest": an interrupted run, read by scanning
        reader = RrdReader(path)
        return reader.stream().filter(content=["/scenario", "/run", "/record/**", "/arena/links"]).to_chunks()


def _column(rb: Any, name: str) -> list[Any] | None:
    i = rb.schema.get_field_index(name)
    return None if i < 0 else rb.column(i).to_pylist()


def _last(rb: Any, name: str) -> Any:
    """The last non-null cell of a column (static rows of one chunk may each set other columns)."""
    vals = [v for v in (_column(rb, name) or []) if v is not None]
    return vals[-1] if vals else None


def read(path: str | Path) -> Recording:
    """Read a recording back; raises :class:`ReadbackError` with a one-line message."""
    path = Path(path)
    if not path.is_file():
        raise ReadbackError(f"no recording at {path}")
    repaired = False
    try:
        chunks = _chunks(path)
    except (RuntimeError, ValueError, OSError):
        with tempfile.TemporaryDirectory() as tmp:
            fixed = Path(tmp) / "repaired.rrd"
            repair(path, fixed)
            try:
                chunks = _chunks(fixed)
            except (RuntimeError, ValueError, OSError) as exc:
                raise ReadbackError(f"{path}: not a readable recording ({str(exc).splitlines()[0]})") from None
        repaired = True
    return _decode(path, chunks, repaired)


def _decode(path: Path, chunks: list[Any], repaired: bool) -> Recording:
    scenario_json = run_json = None
    layouts: dict[str, Layout] = {}
    rows: dict[str, list[np.ndarray]] = {}
    initial: list[float] | None = None
    end: dict[str, float] = {}
    links: dict[int, np.ndarray] = {}
    for ch in chunks:
        ent = ch.entity_path.lstrip("/")
        rb = ch.to_record_batch()
        if ent in ("scenario", "run"):
            text = _last(rb, "TextDocument:text")
            if text:
                if ent == "scenario":
                    scenario_json = text[0]
                else:
                    run_json = text[0]
            continue
        if ent == "arena/links":
            ticks, src, dst = _column(rb, "tick"), _column(rb, "src"), _column(rb, "dst")
            if ticks and src is not None and dst is not None:
                for t, a, b in zip(ticks, src, dst):
                    if t:
                        links[int(t[0])] = np.column_stack([a or [], b or []]).astype(int).reshape(-1, 2)
            continue
        if ent == "record/initial":
            initial = _last(rb, "poses") or initial
            continue
        if ent == "record/end":
            for key in ("last_tick", "wall_s", "ticks_observed"):
                v = _last(rb, key)
                if v:
                    end[key] = float(v[0])
            continue
        if ent != RECORD:
            continue
        for f in rb.schema:
            col = f.name
            if col.startswith("rerun.") or col in ch.timeline_names:
                continue
            if col.endswith(".fields"):
                name = col[: -len(".fields")]
                fields = _last(rb, col)
                if fields is not None:
                    layouts[name] = Layout.from_static(name, fields, _last(rb, f"{name}.tail") or [])
            elif not col.endswith(".tail"):
                rows.setdefault(col, []).extend(np.asarray(v, dtype=np.float64) for v in rb.column(col).to_pylist() if v)
    if scenario_json is None:
        raise ReadbackError(f"{path}: not a fleet recording (no scenario)")
    try:
        s = sc.from_dict(json.loads(scenario_json), "")
    except (sc.ScenarioError, json.JSONDecodeError) as exc:
        raise ReadbackError(f"{path}: the recorded scenario does not load ({exc})") from None
    info = json.loads(run_json) if run_json else {}
    seed = int(info.get("seed", s.run.seed))
    known = message_types()
    msgs: list[Any] = []
    skipped = []
    for name, arrs in rows.items():
        lay, cls = layouts.get(name), known.get(name)
        if lay is None or cls is None or lay.names() != {f.name for f in dataclasses.fields(cls)}:  # unknown or changed
            skipped.append(name)
            continue
        for a in arrs:
            msgs.extend(unpack(lay, a, cls))
    target0 = next((x for x in msgs if isinstance(x, m.TargetState) and x.tick == 0), None)
    if initial is None or target0 is None:
        raise ReadbackError(f"{path}: the recording lacks the initial state")
    N = s.run.robots
    poses = np.asarray(initial, dtype=np.float64).reshape(N, 3).tolist()
    rec = Record.empty(s, [tuple(p) for p in poses], target0)
    msgs.sort(
        key=lambda x: (getattr(x, "tick", 0) if getattr(x, "tick", 0) >= 0 else math.inf, x.TYPE, getattr(x, "robot_id", -1))
    )
    rec.observe(msgs)
    # a tick is complete when every robot's truth is in, but those the fault schedule had
    # killed or frozen in the tick before (they published none)
    have = ~np.isnan(rec.truth).any(axis=2)
    sched = faults.schedule(s)
    for f in sched.faults:
        if f.kind in ("kill", "freeze") and 0 <= f.robot < N:
            have[f.start + 1 : f.end + 1, f.robot] = True
    full = have.all(axis=1)
    last = int(np.flatnonzero(full).max()) if full.any() else 0
    # rows after a gap do not count: the last tick up to which every tick is complete
    gaps = np.flatnonzero(~full)
    if gaps.size:
        last = min(last, int(gaps[0]) - 1)
    closed = "last_tick" in end
    return Recording(rec, seed, info, last, closed, closed and last >= s.ticks, repaired, end, links, tuple(sorted(skipped)))


def recomputed_summary(r: Recording) -> dict[str, Any]:
    """The run's summary recomputed from its recording alone."""
    rec = r.trimmed() if not r.complete else r.record
    wall = r.end.get("wall_s", math.nan)
    summ = report.summary(
        rec,
        transport=str(r.info.get("transport", "unknown")),
        clock=str(r.info.get("clock", "unknown")),
        seed=r.seed,
        wall_s=wall if math.isfinite(wall) else 0.0,
    )
    if not math.isfinite(wall):
        summ["wall_s"] = summ["real_time_factor"] = math.nan
    return summ


def compare_metrics(summ: dict[str, Any], ref: dict[str, Any]) -> list[str]:
    """Keys of the recomputed metrics whose values differ from a run's summary JSON."""
    out = []
    for key, v in summ.items():
        if key in ("wall_s", "real_time_factor") or key not in ref:
            continue
        w = ref[key]
        if isinstance(v, float) and not math.isfinite(v):
            ok = w is None or (isinstance(w, float) and not math.isfinite(w))
        else:
            ok = v == w
        if not ok:
            out.append(f"{key}: {v!r} != {w!r}")
    return out
